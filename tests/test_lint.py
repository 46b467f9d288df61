"""The tree passes its own lint rules (``[tool.ruff]`` in pyproject.toml): a change that breaks them fails here."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_tree_passes_ruff():
    checked = subprocess.run([sys.executable, "-m", "ruff", "check", "app", "simcore", "tests", "migrations"],
                             cwd=ROOT, capture_output=True, text=True)
    assert checked.returncode == 0, checked.stdout + checked.stderr
