"""Test helpers shared by several test folders (``tests/`` is on the import path through its conftest)."""
