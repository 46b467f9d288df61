"""The input layer: CO2MPAS workbooks and the JSON form become one validated, typed case.

``load_input`` detects the format (an xlsx is a zip; anything else must be JSON), reads it, checks
the schema, the mode, the rules and the data quality, and raises ``InputErrors`` with every problem
at once. A ``ValidatedInput`` keeps the canonical case, the warnings and the hash of the raw bytes.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

from app.canonical import large_canonical_json
from app.data import demo_path
from app.inputs.derived import derive_rated_power
from app.inputs.errors import InputError, InputErrors, InputWarning, Locator
from app.inputs.excel import read_workbook
from app.inputs.jsonform import build_case, parse_json, parse_valid_case
from app.inputs.quality import check_quality
from app.inputs.rules import VEHICLE_SECTIONS, Findings, check_raw_time_bases, check_vehicles, validate_case
from app.inputs.schema import CaseInput
from simcore.types import CorrelationCase

Mode = Literal["ta", "declaration", "engineering"]
MODES: tuple[str, ...] = get_args(Mode)
SourceFormat = Literal["xlsx", "json"]
MAX_UPLOAD_BYTES = 20 * 1024 * 1024

ZIP_MAGIC = b"PK\x03\x04"
OLE_MAGIC = b"\xd0\xcf\x11\xe0"

__all__ = [
    "MAX_UPLOAD_BYTES",
    "MODES",
    "CaseInput",
    "InputError",
    "InputErrors",
    "InputWarning",
    "Mode",
    "ValidatedInput",
    "demo_path",
    "load_input",
    "load_input_path",
]


@dataclass(frozen=True)
class ValidatedInput:
    """A case that passed every rule of its mode. ``case`` is canonical (what was kept)."""

    mode: Mode
    case: CaseInput
    warnings: tuple[InputWarning, ...]
    source_format: SourceFormat
    family_id: str | None
    raw_sha256: str

    @classmethod
    def from_canonical(
        cls,
        canonical: bytes,
        *,
        canonical_sha256: str,
        mode: Mode,
        warnings: list[dict],
        source_format: SourceFormat,
        raw_sha256: str,
    ) -> ValidatedInput:
        """The input as ``load_input`` accepted it, rebuilt from its stored ``canonical_json()`` and the
        warnings found then: parsed against the schema, not judged again (the rules and data-quality
        checks of ``mode`` ran at submission and their outcome is in ``warnings``). Canonical bytes that
        no longer match ``canonical_sha256`` (changed after they were stored) are an ``InputErrors``."""
        actual_sha256 = hashlib.sha256(canonical).hexdigest()
        if actual_sha256 != canonical_sha256:
            raise InputErrors(
                [
                    InputError(
                        "canonical_json",
                        actual_sha256,
                        "canonical_sha256",
                        f"The stored input's SHA-256 is {actual_sha256}, not the "
                        f"{canonical_sha256} recorded when it was accepted.",
                    )
                ]
            )
        case = CaseInput.model_validate_json(canonical)
        return cls(
            mode=mode,
            case=case,
            warnings=tuple(InputWarning(**warning) for warning in warnings),
            source_format=source_format,
            family_id=case.vehicle_family_id,
            raw_sha256=raw_sha256,
        )

    def canonical_json(self) -> bytes:
        """Deterministic JSON of ``case`` (``app.canonical.large_canonical_json``: sorted keys, no
        whitespace, UTF-8), its series written from their arrays."""
        return large_canonical_json(self.case.model_dump())

    def sha256(self) -> str:
        """SHA-256 (hex) of the raw bytes as received."""
        return self.raw_sha256

    def to_simcore(self) -> CorrelationCase:
        from app.inputs.to_simcore import correlation_case

        return correlation_case(self.case)


def _format_of(data: bytes, filename: str | None, content_type: str | None) -> SourceFormat:
    if data.startswith(ZIP_MAGIC):
        return "xlsx"
    if data.startswith(OLE_MAGIC):
        raise InputErrors(
            [
                InputError(
                    "file",
                    "an old binary .xls workbook",
                    "format",
                    "This is an old binary .xls workbook; save it as .xlsx (Excel 2007 or later).",
                )
            ]
        )
    declared_xlsx = (filename or "").lower().endswith((".xlsx", ".xlsm")) or "spreadsheet" in (
        content_type or ""
    )
    if declared_xlsx:
        declared = filename if (filename or "").lower().endswith((".xlsx", ".xlsm")) else content_type
        raise InputErrors(
            [
                InputError(
                    "file",
                    declared,
                    "xlsx_container",
                    f"{declared!r} says xlsx, but the file is not a zip workbook (truncated or damaged).",
                )
            ]
        )
    return "json"


def load_input(
    data: bytes, *, filename: str | None = None, content_type: str | None = None, mode: Mode = "declaration"
) -> ValidatedInput:
    """Read and validate one input (xlsx workbook or JSON form). Raises ``InputErrors`` with all errors."""
    if mode not in MODES:
        raise InputErrors(
            [InputError("mode", mode, "mode", f"{mode!r} is not one of {', '.join(MODES)}.")]
        )
    if not isinstance(data, bytes | bytearray | memoryview):
        raise InputErrors(
            [InputError("file", type(data).__name__, "bytes", f"A {type(data).__name__} is not the file's bytes.")]
        )
    data = bytes(data)
    if not data:
        raise InputErrors([InputError("file", 0, "empty", "0 bytes: the input is empty.")])
    if len(data) > MAX_UPLOAD_BYTES:
        raise InputErrors(
            [
                InputError(
                    "file",
                    len(data),
                    "max_upload_size",
                    f"{len(data)} bytes ({len(data) / 2**20:.1f} MiB) are more than the limit of "
                    f"{MAX_UPLOAD_BYTES / 2**20:.0f} MiB.",
                )
            ]
        )
    source_format = _format_of(data, filename, content_type)
    warnings: list[InputWarning] = []
    if source_format == "xlsx":
        workbook = read_workbook(data)
        document, locator, errors = workbook.document, workbook.locator, list(workbook.errors)
        warnings.extend(workbook.warnings)
        if not document:
            raise InputErrors(errors)
        findings = Findings(locator)
        derive_rated_power(document, findings)
        case, schema_errors = build_case(document, locator, workbook.unreadable)
    else:
        locator, document, errors, schema_errors = Locator(), None, [], []
        findings = Findings(locator)
        case = parse_valid_case(data)
        if case is None:  # not a valid case: read it again step by step, to say what is wrong
            document, errors = parse_json(data)
            if document is None:
                raise InputErrors(errors)
            derive_rated_power(document, findings)
            case, schema_errors = build_case(document, locator)
    errors.extend(schema_errors)
    if case is None:
        check_vehicles({key: document.get(key) is not None for key in VEHICLE_SECTIONS}, findings)
        check_raw_time_bases(document, findings)
        raise InputErrors(errors + findings.errors)
    case = validate_case(case, mode, findings)
    check_quality(case, findings)
    errors.extend(findings.errors)
    if errors:
        raise InputErrors(errors)
    return ValidatedInput(
        mode=mode,
        case=case,
        warnings=tuple(warnings + findings.warnings),
        source_format=source_format,
        family_id=case.vehicle_family_id,
        raw_sha256=hashlib.sha256(data).hexdigest(),
    )


def load_input_path(path: str | Path, *, mode: Mode = "declaration") -> ValidatedInput:
    """``load_input`` on a file; a missing or oversized file is an ``InputErrors`` too."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_UPLOAD_BYTES:
            raise InputErrors(
                [
                    InputError(
                        "file",
                        size,
                        "max_upload_size",
                        f"{path.name} has {size} bytes ({size / 2**20:.1f} MiB), more than the limit of "
                        f"{MAX_UPLOAD_BYTES / 2**20:.0f} MiB.",
                    )
                ]
            )
        data = path.read_bytes()
    except OSError as error:
        raise InputErrors(
            [InputError("file", str(path), "file", f"Cannot read {path}: {error.strerror}.")]
        ) from None
    return load_input(data, filename=path.name, mode=mode)
