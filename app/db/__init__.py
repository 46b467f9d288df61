"""Persistence: the tables (``models``) and how to connect to them (``session``)."""
