"""A family of vehicle L alone (the JRC demo-2 workbook of input version 2.2.6, as given) through the real
service on SQLite and PostgreSQL: TA submission over HTTP, a worker process, the result, its report, the
signed EC record, the ledger, the portal's page and plots, the audit statistics and export."""

from __future__ import annotations

import csv
import io

import openpyxl
import pytest
from access_helpers import bearer, organisation_key
from fastapi.testclient import TestClient
from helpers.portal import sign_in
from test_workers import start_worker, stop, wait_until_all_succeeded

from app.main import create_app
from app.media import XLSX_MEDIA_TYPE
from app.ta.ledger import verify
from app.ta.records import verify_record
from app.ta.signing import load_or_create_key
from tests.app.inputs.conftest import SHARED_DIR

pytestmark = pytest.mark.slow
L_ONLY_WORKBOOK = SHARED_DIR / "data" / "co2mpas-physics-cases" / "jrc-demo-2" / "case.xlsx"


def test_a_family_of_vehicle_l_alone_runs_from_submission_to_ec_record(settings, session_factory):
    manufacturer = organisation_key(session_factory, "Demo Motors", "manufacturer", "manufacturer", wmis=["AAA"])
    auditor = organisation_key(session_factory, "Commission", "commission", "auditor")
    with TestClient(create_app(settings), headers=bearer(manufacturer)) as client:
        accepted = client.post(
            "/api/v1/submissions",
            data={"mode": "ta"},
            files={"file": (L_ONLY_WORKBOOK.name, L_ONLY_WORKBOOK.read_bytes(), XLSX_MEDIA_TYPE)},
        )
        assert accepted.status_code == 202, accepted.text
        job_id = accepted.json()["job_id"]
        worker = start_worker(settings, "worker-vehicle-l")
        try:
            wait_until_all_succeeded(session_factory, [job_id], 180)
        finally:
            stop([worker])
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        result = client.get(job["result_url"]).json()

        document, verdict = result["document"], result["verdict"]
        assert document["nedc_h"] is None and document["wltp_h"] is None
        assert document["nedc_l"]["declared_g_km"] == 144.1 and document["wltp_l"]["co2_g_km"] > 0
        assert set(document["calibration"]) == {"wltp_l"}
        assert verdict["cycles"]["nedc_h"] is None and verdict["vehicles"] == ["L"]
        nedc_l = verdict["cycles"]["nedc_l"]
        assert nedc_l["deviation_pct"] == pytest.approx((document["nedc_l"]["co2_g_km"] / 144.1 - 1) * 100)
        assert "a one-vehicle family: vehicle L only" in verdict["message"]
        assert result["deviation_pct"] == {"nedc_h": None, "nedc_l": nedc_l["deviation_pct"]}
        assert document["deviation_pct"]["nedc_h"] is None
        assert any(warning["code"] == "derived" for warning in document["warnings"])

        report = openpyxl.load_workbook(io.BytesIO(client.get(result["report_url"]).content), read_only=True)
        assert "NEDC-L prediction" in report.sheetnames and "NEDC-H prediction" not in report.sheetnames
        summary_cycles = [row[0] for row in report["Summary"].iter_rows(values_only=True) if row]
        assert "NEDC-L" in summary_cycles and "NEDC-H" not in summary_cycles

        notification = client.get(result["notification_url"]).json()
        record = notification["record"]
        assert record["cycles"]["nedc_h"] is None
        assert record["cycles"]["nedc_l"]["deviation_pct"] == nedc_l["deviation_pct"]
        low, high = record["cycles"]["nedc_l"]["interval_g_km"]
        assert low < record["cycles"]["nedc_l"]["predicted_g_km"] < high
        assert record["cycles"]["nedc_l"]["interval_g_km"] == result["document"]["nedc_l"]["interval_g_km"]
        phase_intervals = record["cycles"]["nedc_l"]["phase_intervals_g_km"]
        assert phase_intervals == result["document"]["nedc_l"]["phase_intervals_g_km"] and set(phase_intervals) == {"udc", "eudc"}
        assert record["family_id"] == "IP-10-AAA-2017-1003" and record["draw"]["record"]["family_id"] == record["family_id"]
        key = load_or_create_key(settings.resolved_signing_key_path)
        assert verify_record(record, key.public_key) == []
        with session_factory() as session:
            assert verify(session, key.public_key, key.key_id).first is None

        client.headers.clear()
        sign_in(client, manufacturer)
        page = client.get(f"/portal/results/{job_id}")
        assert page.status_code == 200
        assert 'data-absent="nedc_h"' in page.text and "vehicle L only" in page.text
        assert f'data-interval="nedc_l">{low:.2f} – {high:.2f}<' in page.text
        assert 'class="error-bar"' in page.text
        for phase, (phase_low, phase_high) in phase_intervals.items():
            assert f'data-interval="nedc_l.{phase}">{phase_low:.2f} – {phase_high:.2f}<' in page.text
        assert "WLTP-L engine speed" in page.text and "WLTP-H engine speed" not in page.text

        client.headers.update(bearer(auditor))
        statistics = client.get("/api/v1/audit/statistics").json()
        assert statistics["cycles"]["nedc_l"]["all"]["count"] == 1
        assert statistics["cycles"]["nedc_h"]["all"] == {"count": 0}
        exported = list(csv.DictReader(io.StringIO(client.get("/api/v1/audit/results.csv").text)))
        assert len(exported) == 1 and exported[0]["nedc_h_deviation_pct"] == ""
        assert float(exported[0]["nedc_l_deviation_pct"]) == pytest.approx(nedc_l["deviation_pct"])
