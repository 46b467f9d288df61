"""What the input layer tells a person about their input: errors that stop the run, warnings that do not.

``loc`` names where the problem is: a path in the JSON form (``wltp_h.road_load.test_mass_kg``,
``wltp_h.series.times_s[56]``) or, for a workbook, the sheet, cell and template id
(``Inputs.mt!D31 test_mass [WLTP-H]``, ``WLTP-H!A59 times``). An error's ``message`` says what is wrong
with the value found there and which rule it breaks, and never names the place again: a person reads
``loc`` and ``message`` together as one sentence (``refusal_line``), in the CLI as in the API's 422.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class InputError:
    """One reason the input cannot be used: where, the offending value, the rule broken, and why.

    ``value`` is what was found at ``loc`` (``None`` when nothing was: a missing value has none to show)
    and ``message`` shows it as ``shown(value)`` does."""

    loc: str
    value: object
    rule: str
    message: str

    def as_dict(self) -> dict:
        return {"loc": self.loc, "value": jsonable(self.value), "rule": self.rule, "message": self.message}


@dataclass(frozen=True)
class InputWarning:
    """Something a person should look at; the run goes ahead. ``value`` is the number behind it, if any."""

    loc: str
    code: str
    message: str
    value: float | None = None

    def as_dict(self) -> dict:
        return {"loc": self.loc, "code": self.code, "message": self.message, "value": self.value}


class InputErrors(Exception):
    """Raised with every error found at once, so that a person can fix the input in one pass."""

    def __init__(self, errors: list[InputError]):
        self.errors = list(errors)
        super().__init__(f"{len(self.errors)} input error(s): " + "; ".join(e.message for e in self.errors[:5]))

    def __reduce__(self):  # pickled by its errors (a submission process hands it to the API process)
        return type(self), (self.errors,)

    def as_list(self) -> list[dict]:
        return [error.as_dict() for error in self.errors]


def refusal_line(error: dict) -> str:
    """One error (``InputError.as_dict()``, or an error of the API's 422) as the sentence a person reads:
    where, then what is wrong there (its value and rule), then the rule's id to look it up."""
    return f"{error['loc']}: {error['message']} [rule {error['rule']}]"


def shown(value: object) -> str:
    """A value as a message quotes it: numbers as ``:g``, text quoted, a structure by its size."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, str):
        return repr(value if len(value) <= 60 else value[:57] + "...")
    if isinstance(value, dict):
        return f"an object of {len(value)} field{'' if len(value) == 1 else 's'}"
    if isinstance(value, list | tuple) or hasattr(value, "shape"):
        return f"a list of {len(value)} value{'' if len(value) == 1 else 's'}"
    return repr(value)


def jsonable(value: object) -> object:
    """A short JSON-able rendering of an offending value (arrays and long strings are cut)."""
    if value is None or isinstance(value, bool | int | float):
        if isinstance(value, float) and value != value:  # NaN is not JSON
            return "NaN"
        if isinstance(value, float) and value in (float("inf"), float("-inf")):
            return str(value)
        return value
    text = value if isinstance(value, str) else repr(value)
    return text if len(text) <= 200 else text[:197] + "..."


@dataclass(frozen=True)
class CellRef:
    """Where a model field came from in a workbook: a cell, or the first data cell of a series column."""

    sheet: str
    column: str
    row: int
    template_id: str

    def at(self, index: int | None = None) -> str:
        row = self.row if index is None else self.row + index
        return f"{self.sheet}!{self.column}{row} {self.template_id}"


class Locator:
    """Turns a model path (``wltp_h.series.times_s``) into the place a person should look.

    For JSON the path itself (with ``[index]`` for a series sample); for a workbook the cell, found
    from the references the reader recorded (a path without a cell keeps its model name).
    """

    def __init__(self, cells: dict[str, CellRef] | None = None, template_names: dict[str, str] | None = None):
        self._cells = cells or {}
        self._template_names = template_names or {}

    def __call__(self, path: str, index: int | None = None) -> str:
        cell = self._cells.get(path)
        if cell is None:
            # A parent path may be recorded (e.g. a whole helper-sheet vector for one of its elements).
            parent = path.rsplit(".", 1)[0] if "." in path else None
            cell = self._cells.get(parent) if parent else None
        if cell is not None:
            return f"{cell.at(index)} ({path})"
        where = self._template_names.get(path)
        suffix = f"[{index}]" if index is not None else ""
        return f"{where} ({path}{suffix})" if where else f"{path}{suffix}"
