"""Where the shared development data lie: ``shared/data`` beside this checkout."""

from pathlib import Path

SHARED_DATA = Path(__file__).resolve().parents[3] / "shared" / "data"
