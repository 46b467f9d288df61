"""An automatic's shift model is the family's, on a real input file with a known NEDC: dev case-024, an 8-speed
automatic whose two tests, calibrated apart, put the NEDC's 70 km/h cruise a gear apart (NEDC-H EUDC −5.3 %)."""

from __future__ import annotations

import json

import numpy as np
from helpers.shared_data import SHARED_DATA

from app.inputs import load_input_path
from simcore.correlate import correlate

FOLDER = SHARED_DATA / "dev-cases" / "case-024"


def test_both_tests_of_an_automatic_family_report_one_shift_model():
    result = correlate(load_input_path(FOLDER / "case.xlsx", mode="declaration").to_simcore())
    shift_parameters = [
        {k: v for k, v in result.calibrations[name].parameters.items() if k.startswith("shifting_")}
        for name in ("wltp_h", "wltp_l")
    ]
    assert shift_parameters[0] and shift_parameters[0] == shift_parameters[1]

    truth = json.loads((FOLDER / "truth.json").read_text())
    cruise_rpm = {}
    for cycle in ("nedc_h", "nedc_l"):
        predicted = getattr(result, cycle)
        low, high = predicted.uncertainty.phases["eudc"].interval_g_km
        assert low <= truth[cycle]["eudc"] <= high, cycle
        cruise = np.abs(np.asarray(predicted.series["velocity_kmh"]) - 70.0) < 0.01
        cruise_rpm[cycle] = float(np.mean(np.asarray(predicted.series["engine_speed_rpm"])[cruise]))
    # The two vehicles' cruise loads differ by a few hundred watts: one box holds one gear at 70 km/h (apart,
    # the tests' limits ran NEDC-H's cruises at 1602 rpm, NEDC-L's at 2114).
    assert abs(cruise_rpm["nedc_h"] - cruise_rpm["nedc_l"]) < 50.0
