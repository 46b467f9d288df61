"""The correlation service: one validated input through simcore, answered as a result document."""

from __future__ import annotations

from app.canonical import PlainJSON
from app.inputs import ValidatedInput
from app.reports.document import result_document
from simcore.correlate import correlate


def run_correlation(validated: ValidatedInput) -> PlainJSON:
    """Calibrate on the WLTP tests of ``validated``, predict its NEDCs; the result document."""
    return result_document(correlate(validated.to_simcore()), validated)
