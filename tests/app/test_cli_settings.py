"""Every ``co2ta`` command refuses a bad ``CO2TA_*`` setting before it does anything, with a message that
names each variable, its value and the rule, and exit status 1 (not a traceback)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest


@pytest.mark.parametrize("command", [["serve"], ["worker"], ["migrate"], ["demo"], ["orgs", "list"]])
def test_a_refused_setting_is_named_with_its_value_and_rule(command, tmp_path):
    environment = {
        **os.environ,
        "CO2TA_DATA_DIR": str(tmp_path / "data"),
        "CO2TA_WORKER_NICENESS": "25",
        "CO2TA_VERDICT_POLICY__TOLERANCE_PCT": "-1",
    }
    environment.pop("CO2TA_DATABASE_URL", None)
    finished = subprocess.run(
        [sys.executable, "-m", "app.cli", *command], env=environment, capture_output=True, text=True, timeout=120
    )
    assert finished.returncode == 1, finished.stderr
    assert "Traceback" not in finished.stderr
    assert "CO2TA_WORKER_NICENESS='25': Input should be less than or equal to 19" in finished.stderr
    assert "CO2TA_VERDICT_POLICY__TOLERANCE_PCT='-1': Input should be greater than 0" in finished.stderr
    assert not (tmp_path / "data").exists()  # no database, key or folder was made
