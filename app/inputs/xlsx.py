"""The cells of an xlsx workbook, read straight from its zip: the workbook reader's own xlsx layer.

openpyxl builds an object for every styled empty cell of the CO2MPAS template (~12 MB of sheet XML
in the demo, most of it ``<c r="A5" s="3"/>``) and needed ~0.25 s a workbook. This reads only the
parts the reader asks for and gives the values ``openpyxl.load_workbook(read_only=True,
data_only=True)`` gives: numbers as ``int`` or ``float`` as written, shared, inline and formula
strings, booleans, error codes as their text (``'#N/A'``), and numbers styled as dates as
``datetime``, ``time`` or ``timedelta``.

The package parts and the scalar sheets are parsed with ElementTree. The time-series sheets are
read by ``Workbook.series``: numpy finds the cells that hold a value in the sheet's bytes (a fifth
of its elements), the numbers among them are converted as the old regular-expression scan did
(``float`` of the text, whatever the style), any other cell among the data rows is parsed on its
own, and a sheet written in a way the scan does not read (cells without their ``r`` reference or
with attributes before it, values with attributes, rows out of order) is parsed whole with
ElementTree instead.

A part is inflated from the workbook's bytes, to the size its zip directory entry gives (which
``check_zip_container`` has bounded) and checked against its CRC: a sheet is read whole, except where
only its first rows are asked for, as openpyxl streamed them.
"""

from __future__ import annotations

import io
import posixpath
import re
import struct
import zipfile
import zlib
from dataclasses import dataclass
from datetime import date, datetime, time, timedelta
from typing import Any
from xml.etree import ElementTree

import numpy as np

MAIN_NS = "http://schemas.openxmlformats.org/spreadsheetml/2006/main"
RELATIONSHIPS_NS = "http://schemas.openxmlformats.org/officeDocument/2006/relationships"
PACKAGE_RELATIONSHIPS_NS = "http://schemas.openxmlformats.org/package/2006/relationships"
CONTENT_TYPES_NS = "http://schemas.openxmlformats.org/package/2006/content-types"
CONTENT_TYPES_PART = "[Content_Types].xml"
STYLES_PART = "xl/styles.xml"
WORKBOOK_CONTENT_TYPES = (
    "application/vnd.ms-excel.template.macroEnabled.main+xml",
    "application/vnd.openxmlformats-officedocument.spreadsheetml.template.main+xml",
    "application/vnd.ms-excel.sheet.macroEnabled.main+xml",
    "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet.main+xml",
)
SHARED_STRINGS_CONTENT_TYPE = "application/vnd.openxmlformats-officedocument.spreadsheetml.sharedStrings+xml"

_ROW = f"{{{MAIN_NS}}}row"
_CELL = f"{{{MAIN_NS}}}c"
_VALUE = f"{{{MAIN_NS}}}v"
_INLINE_STRING = f"{{{MAIN_NS}}}is"
_TEXT = f"{{{MAIN_NS}}}t"
_RUN = f"{{{MAIN_NS}}}r"
_STRING_ITEM = f"{{{MAIN_NS}}}si"

STREAM_CHUNK_BYTES = 8 * 1024
"""How much of a sheet is inflated at a time when only its first rows are read."""
_LOCAL_HEADER_SIGNATURE = b"PK\x03\x04"
_LOCAL_HEADER_BYTES = 30

# ECMA-376 §18.8.30: the built-in number formats that show a date or a time; 46 ([h]:mm:ss) elapsed time.
BUILTIN_DATE_FORMATS = frozenset(range(14, 23)) | {45, 46, 47}
BUILTIN_ELAPSED_FORMATS = frozenset({46})
EPOCH_1900 = datetime(1899, 12, 30)
EPOCH_1904 = datetime(1904, 1, 1)
MILLISECONDS_PER_DAY = 86_400_000

_FORMAT_LITERALS = re.compile(r'"[^"]*"|\\.|_.|\[(?![hms]+\])[^\]]*\]', re.I)
_DATE_TOKEN = re.compile(r"[dmyhs]", re.I)
_ELAPSED_TOKEN = re.compile(r"\[(?:h+|m+|s+)\]", re.I)
_REFERENCE = re.compile(r"([A-Z]{1,3})(\d+)")
_EMPTY_CELL_OR_FORMULA = re.compile(rb'<c r="[A-Z]+\d+"[^>]*/>|<f\b[^>]*/>|<f\b[^>]*>[^<]*</f>')


class XlsxError(Exception):
    """A part of the workbook is missing, or is not what the package says it is."""


def column_number(letters: str) -> int:
    """``'A'`` → 1, ``'AB'`` → 28."""
    number = 0
    for letter in letters:
        number = number * 26 + ord(letter) - 64
    return number


def column_letters(number: int) -> str:
    """1 → ``'A'``, 28 → ``'AB'``."""
    letters = ""
    while number:
        number, remainder = divmod(number - 1, 26)
        letters = chr(65 + remainder) + letters
    return letters


class Workbook:
    """An xlsx workbook opened from its bytes: its sheet names, and the cells of a sheet on demand.

    Opening reads the package's content types, the workbook part and its relationships, the shared
    strings and the styles (what openpyxl read when it opened a workbook); a sheet is read when asked.
    """

    def __init__(self, data: bytes):
        self._data = data
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            self._entries = {entry.filename: entry for entry in archive.infolist()}
        content_types = self._parse(CONTENT_TYPES_PART)
        workbook_part = _workbook_part(content_types)
        workbook = self._parse(workbook_part)
        folder, name = posixpath.split(workbook_part)
        targets = _relationship_targets(self._parse(posixpath.join(folder, "_rels", f"{name}.rels")), folder)
        self._sheet_parts: dict[str, str] = {}
        for sheet in workbook.iterfind(f"{{{MAIN_NS}}}sheets/{{{MAIN_NS}}}sheet"):
            relationship = sheet.get(f"{{{RELATIONSHIPS_NS}}}id")
            if not relationship:
                continue  # a sheet entry without its part: openpyxl leaves it out too
            if relationship not in targets:
                raise XlsxError(f"Sheet {sheet.get('name')!r} refers to {relationship}, which the workbook's "
                                "relationships do not list.")
            if targets[relationship] in self._entries:
                self._sheet_parts[sheet.get("name", "")] = targets[relationship]
        self.sheetnames = list(self._sheet_parts)
        self._parsed_sheets: dict[str, dict[int, dict[int, Any]]] = {}
        """The sheets read whole (a helper sheet is read by each reference to it)."""
        properties = workbook.find(f"{{{MAIN_NS}}}workbookPr")
        self._date1904 = properties is not None and properties.get("date1904", "0").lower() in ("1", "true")
        strings_part = next((entry.get("PartName", "") for entry in content_types
                             if entry.get("ContentType") == SHARED_STRINGS_CONTENT_TYPE), None)
        self._strings = _shared_strings(self._parse(strings_part.lstrip("/"))) if strings_part else []
        self._date_styles, self._elapsed_styles = (
            _date_styles(self._parse(STYLES_PART)) if STYLES_PART in self._entries else (frozenset(), frozenset())
        )

    # -- parts -----------------------------------------------------------------------------------------

    def _read(self, part: str) -> bytes:
        """The whole part, inflated and checked against its size and CRC."""
        entry = self._entry(part)
        compressed = self._compressed(entry)
        if entry.compress_type == zipfile.ZIP_STORED:
            content = compressed
        else:
            content = zlib.decompressobj(-zlib.MAX_WBITS).decompress(compressed, entry.file_size + 1)
        if len(content) != entry.file_size or zlib.crc32(content) != entry.CRC:
            raise zipfile.BadZipFile(f"Bad CRC-32 for file {part!r}")  # zipfile's words for a damaged part
        return content

    def _stream(self, part: str):
        """The part inflated a chunk at a time, for a reader that may stop early (nothing is checked)."""
        entry = self._entry(part)
        compressed = self._compressed(entry)
        if entry.compress_type == zipfile.ZIP_STORED:
            yield from (compressed[start:start + STREAM_CHUNK_BYTES]
                        for start in range(0, len(compressed), STREAM_CHUNK_BYTES))
            return
        inflater = zlib.decompressobj(-zlib.MAX_WBITS)
        chunk = inflater.decompress(compressed, STREAM_CHUNK_BYTES)
        while chunk:
            yield chunk
            chunk = inflater.decompress(inflater.unconsumed_tail, STREAM_CHUNK_BYTES)

    def _entry(self, part: str) -> zipfile.ZipInfo:
        if part not in self._entries:
            raise KeyError(f"There is no item named {part!r} in the archive")
        entry = self._entries[part]
        if entry.flag_bits & 0x1:
            raise XlsxError(f"Part {part!r} is encrypted.")
        if entry.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise XlsxError(f"Part {part!r} is compressed with method {entry.compress_type}, which xlsx does not use.")
        return entry

    def _compressed(self, entry: zipfile.ZipInfo) -> bytes:
        """The part's bytes as stored, after its local header (which must name the part)."""
        header = self._data[entry.header_offset:entry.header_offset + _LOCAL_HEADER_BYTES]
        if len(header) < _LOCAL_HEADER_BYTES or not header.startswith(_LOCAL_HEADER_SIGNATURE):
            raise zipfile.BadZipFile("Bad magic number for file header")
        name_length, extra_length = struct.unpack("<HH", header[26:30])
        start = entry.header_offset + _LOCAL_HEADER_BYTES
        name = self._data[start:start + name_length]
        if name != entry.orig_filename.encode("utf-8" if entry.flag_bits & 0x800 else "cp437"):
            raise zipfile.BadZipFile(f"File name in directory {entry.orig_filename!r} and header {name!r} differ.")
        start += name_length + extra_length
        return self._data[start:start + entry.compress_size]

    def _parse(self, part: str) -> ElementTree.Element:
        return ElementTree.fromstring(self._read(part))

    # -- cells -----------------------------------------------------------------------------------------

    def rows(self, sheet: str, *, min_row: int = 1, max_row: int | None = None, min_col: int = 1,
             max_col: int | None = None) -> list[tuple]:
        """The cell values of rows ``min_row``… (to ``max_row``, or the last row written), as openpyxl's
        read-only ``iter_rows(values_only=True)`` gives them: one tuple a row from column ``min_col`` to
        ``max_col`` (or the row's last cell), a missing row as an empty tuple (``None``s with ``max_col``).
        """
        if sheet in self._parsed_sheets:
            rows = self._parsed_sheets[sheet]
        elif max_row is None:
            xml = _without_empty_cells(self._read(self._sheet_parts[sheet]))
            rows = self._parsed_sheets[sheet] = _parsed_rows([xml], self._cell_value, None)
        else:
            rows = _parsed_rows(self._stream(self._sheet_parts[sheet]), self._cell_value, max_row)
        return _rows_as_openpyxl_gives_them(rows, min_row, max_row, min_col, max_col)

    def series(self, sheet: str, first_row: int, width: int) -> SeriesColumns:
        """The data rows of a time-series sheet: ``width`` columns from ``first_row`` down to the row before
        the first empty cell of column A. Numbers are floats whatever their style (a time is a number of
        seconds here, not a time of day)."""
        xml = self._read(self._sheet_parts[sheet])
        scanned = _scan_value_cells(xml, first_row, width)
        if scanned is None:
            rows = _parsed_rows([_without_empty_cells(xml)], self._series_cell_value, None)
            return SeriesColumns.from_rows(_rows_as_openpyxl_gives_them(rows, first_row, None, 1, width), width)
        others = {(row, column): self._series_cell_value(cell) for row, column, cell in scanned.others}
        return SeriesColumns.from_cells(xml, scanned, others, first_row, width)

    def _cell_value(self, cell: ElementTree.Element) -> Any:
        return _cell_value(cell, self._strings, self._date_value)

    def _series_cell_value(self, cell: ElementTree.Element) -> Any:
        return _cell_value(cell, self._strings, None)

    def _date_value(self, number: int | float, style: int) -> Any:
        if style not in self._date_styles:
            return number
        try:
            if style in self._elapsed_styles:
                return timedelta(milliseconds=round(number * MILLISECONDS_PER_DAY))
            return _serial_date(number, self._date1904)
        except (OverflowError, ValueError):
            return "#VALUE!"  # beyond the dates Python has: an error value, as openpyxl gave


# -- the package's small parts -------------------------------------------------------------------------


def _workbook_part(content_types: ElementTree.Element) -> str:
    declared = {entry.get("ContentType"): entry.get("PartName", "")
                for entry in content_types.iterfind(f"{{{CONTENT_TYPES_NS}}}Override")}
    for content_type in WORKBOOK_CONTENT_TYPES:
        if content_type in declared:
            return declared[content_type].lstrip("/")
    defaults = {entry.get("ContentType") for entry in content_types.iterfind(f"{{{CONTENT_TYPES_NS}}}Default")}
    if defaults.intersection(WORKBOOK_CONTENT_TYPES):
        return "xl/workbook.xml"
    raise XlsxError("The package's content types name no workbook part.")


def _relationship_targets(relationships: ElementTree.Element, folder: str) -> dict[str, str]:
    """Relationship id → the part it names, as a path inside the zip."""
    targets = {}
    for relationship in relationships.iterfind(f"{{{PACKAGE_RELATIONSHIPS_NS}}}Relationship"):
        target = relationship.get("Target", "")
        if relationship.get("TargetMode") == "External":
            continue
        targets[relationship.get("Id")] = (
            target[1:] if target.startswith("/") else posixpath.normpath(posixpath.join(folder, target))
        )
    return targets


def _text_content(element: ElementTree.Element) -> str:
    """The text of a string item or an inline string: its ``t`` and the ``t`` of each rich-text run
    (phonetic runs are annotations, not text)."""
    plain = element.find(_TEXT)
    texts = [plain.text] if plain is not None and plain.text is not None else []
    texts += [run.findtext(_TEXT) or "" for run in element.iterfind(_RUN)]
    return "".join(texts)


def _shared_strings(table: ElementTree.Element) -> list[str]:
    # openpyxl drops 'x005F_' (the escape of a literal '_xHHHH_'), so the old reader saw the strings so
    return [_text_content(item).replace("x005F_", "") for item in table.iterfind(_STRING_ITEM)]


def _date_styles(styles: ElementTree.Element) -> tuple[frozenset[int], frozenset[int]]:
    """The cell styles (indices into ``cellXfs``) whose number format shows a date or time, and those of
    them that show elapsed time (``[h]:mm:ss``)."""
    custom = {int(entry.get("numFmtId", -1)): entry.get("formatCode", "")
              for entry in styles.iterfind(f"{{{MAIN_NS}}}numFmts/{{{MAIN_NS}}}numFmt")}
    dates, elapsed = set(), set()
    for index, style in enumerate(styles.iterfind(f"{{{MAIN_NS}}}cellXfs/{{{MAIN_NS}}}xf")):
        format_id = int(style.get("numFmtId", 0))
        if format_id in custom:
            shown = _FORMAT_LITERALS.sub("", custom[format_id].split(";")[0])
            is_date, is_elapsed = bool(_DATE_TOKEN.search(shown)), bool(_ELAPSED_TOKEN.search(shown))
        else:
            is_date, is_elapsed = format_id in BUILTIN_DATE_FORMATS, format_id in BUILTIN_ELAPSED_FORMATS
        if is_date:
            dates.add(index)
        if is_date and is_elapsed:
            elapsed.add(index)
    return frozenset(dates), frozenset(elapsed)


def _serial_date(serial: int | float, date1904: bool) -> datetime | time:
    """An Excel date serial as a datetime (a time of day below 1)."""
    days, fraction = divmod(serial, 1)
    clock = timedelta(milliseconds=round(fraction * MILLISECONDS_PER_DAY))
    if 0 <= serial < 1 and clock.days == 0:
        return (datetime.min + clock).time()
    if not date1904 and 0 < serial < 60:
        days += 1  # the 1900 system counts a 29 February 1900 that never was from serial 60 on
    return (EPOCH_1904 if date1904 else EPOCH_1900) + timedelta(days=days) + clock


def _iso_date(text: str) -> datetime | date | time:
    if "T" in text or " " in text.strip():
        return datetime.fromisoformat(text)
    if ":" in text:
        return time.fromisoformat(text)
    return date.fromisoformat(text)


def _number(text: str) -> int | float:
    return float(text) if "." in text or "e" in text or "E" in text else int(text)


def _cell_value(cell: ElementTree.Element, strings: list[str], date_value) -> Any:
    """The value of one ``c`` element; ``date_value(number, style)`` turns date-styled numbers into
    dates (``None``: numbers stay numbers)."""
    kind = cell.get("t", "n")
    if kind == "inlineStr":
        inline = cell.find(_INLINE_STRING)
        return None if inline is None else _text_content(inline)
    text = cell.findtext(_VALUE) or None
    if text is None:
        return None
    if kind == "n":
        number = _number(text)
        return date_value(number, int(cell.get("s") or 0)) if date_value else number
    if kind == "s":
        return strings[int(text)]
    if kind == "b":
        return bool(int(text))
    if kind == "d":
        return _iso_date(text)
    return text  # "str": a formula's text; "e": an error code such as #N/A


# -- rows, as openpyxl's read-only worksheet gives them -----------------------------------------------


def _parsed_rows(chunks, cell_value, max_row: int | None) -> dict[int, dict[int, Any]]:
    """Row number → column number → value of the cells of a sheet's XML (fed in chunks), up to the first
    row after ``max_row``. A row or cell without its ``r`` follows the previous one, and a row that does
    not come after the rows before it is left out, as openpyxl reads them."""
    parser = ElementTree.XMLPullParser(("end",))
    rows: dict[int, dict[int, Any]] = {}
    row_number = last_kept = 0
    for chunk in chunks:
        parser.feed(chunk)
        for _, element in parser.read_events():
            if element.tag != _ROW:
                continue
            row_number = _row_number(element.get("r"), row_number)
            if row_number > last_kept:
                last_kept = row_number
                values = rows[row_number] = {}
                if max_row is not None and row_number > max_row:
                    return rows
                column = 0
                for cell in element:  # openpyxl counts every child of a row as a cell
                    reference = cell.get("r")
                    column = column_number(_REFERENCE.fullmatch(reference)[1]) if reference else column + 1
                    values[column] = cell_value(cell) if len(cell) else None  # a styled empty cell has no child
            element.clear()
    return rows


def _without_empty_cells(xml: bytes) -> bytes:
    """A sheet without its styled empty cells and its formulas (the values they cached are kept), which
    ElementTree would build for nothing; only where every cell has its reference, since an empty cell
    counts in the column of a following cell without one."""
    if xml.count(b"<c ") + xml.count(b"<c>") != xml.count(b'<c r="'):
        return xml
    return _EMPTY_CELL_OR_FORMULA.sub(b"", xml)


def _row_number(attribute: str | None, previous: int) -> int:
    if attribute is None:
        return previous + 1
    try:
        return int(attribute)
    except ValueError:
        number = float(attribute)
        if not number.is_integer():
            raise ValueError(f"{attribute} is not a valid row number") from None
        return int(number)


def _rows_as_openpyxl_gives_them(rows: dict[int, dict[int, Any]], min_row: int, max_row: int | None,
                                 min_col: int, max_col: int | None) -> list[tuple]:
    written = [number for number in rows if number >= min_row and (max_row is None or number <= max_row)]
    last = max(written, default=min_row - 1)
    if max_row is not None and any(number > max_row for number in rows):
        last = max_row  # openpyxl fills the rows up to max_row when the sheet goes on beyond it
    empty = (None,) * (max_col + 1 - min_col) if max_col else ()
    table = []
    for number in range(min_row, last + 1):
        cells = rows.get(number)
        if not cells:
            table.append(empty)
            continue
        end = max_col or list(cells)[-1]
        table.append(tuple(cells.get(column) for column in range(min_col, end + 1)))
    return table


# -- the time-series scan ------------------------------------------------------------------------------

_LT, _GT, _QUOTE, _APOSTROPHE, _EQUALS, _SLASH, _SPACE = (ord(char) for char in '<>"\'=/ ')
_MAX_REFERENCE_DIGITS = 7  # XFD1048576
_SHEET_DATA_START = re.compile(rb"<sheetData\b[^>]*>")
_MAIN_NS_DECLARATION = b'xmlns="' + MAIN_NS.encode() + b'"'
_NAMESPACE_DECLARATION = re.compile(rb'xmlns(?::[\w.-]+)?="[^"]*"')


@dataclass
class _ScannedCells:
    """What ``_scan_value_cells`` found in the rows and columns asked for."""

    rows: np.ndarray
    columns: np.ndarray
    text_starts: np.ndarray
    text_ends: np.ndarray
    """Where the ``<v>`` text of each cell that holds a number lies in the sheet's XML."""
    others: list[tuple[int, int, ElementTree.Element]]
    """Row, column and element of every other cell that holds something (a string, a boolean, an error)."""


def _scan_value_cells(xml: bytes, first_row: int, width: int) -> _ScannedCells | None:
    """The cells of rows ``first_row``… and columns 1…``width`` that hold something; ``None`` when the
    sheet is not written as this scan reads it.

    Each ``<`` of the sheet data, up to the last cell that is not empty (the styled empty cells
    after it cost nothing), is told by the two bytes after it. A ``<v>`` or ``<is>`` belongs to the
    last ``<c`` before it, whose ``r`` is read in place and whose ``t`` attribute, if any, lies inside
    that tag; the ``<v>`` of a cell without a type or of type ``n`` holds a number.
    """
    opening = _SHEET_DATA_START.search(xml)
    closing = xml.rfind(b"</sheetData>")
    if opening is None or closing < opening.end() or _MAIN_NS_DECLARATION not in xml[:opening.start()]:
        return None
    end = max(xml.rfind(b"</c>", opening.end(), closing), opening.end())  # styled empty cells are <c …/>
    buffer = np.frombuffer(xml, dtype=np.uint8)
    tags = np.flatnonzero(buffer[opening.end():end] == _LT) + opening.end()
    second, third = buffer[tags + 1], buffer[tags + 2]
    is_cell = second == ord("c")
    cells = tags[is_cell]
    is_value = second == ord("v")
    is_held = is_value | ((second == ord("i")) & (third == ord("s")))
    value_ends = tags[np.flatnonzero(is_value) + 1]  # the tag after each <v>, its </v>
    if not (np.all(third[is_value] == _GT) and np.all(buffer[value_ends + 1] == _SLASH)
            and np.all(buffer[value_ends + 2] == ord("v")) and np.all(buffer[value_ends + 3] == _GT)):
        return None  # a <v> with attributes, or whose text is not plain
    held = tags[is_held]
    if held.size and (cells.size == 0 or held[0] < cells[0]):
        return None  # a value outside every cell
    owner = np.searchsorted(cells, held) - 1
    owners = cells[owner]
    if not (np.all(buffer[owners + 2] == _SPACE) and np.all(buffer[owners + 3] == ord("r"))
            and np.all(buffer[owners + 4] == _EQUALS) and np.all(buffer[owners + 5] == _QUOTE)):
        return None  # a cell without its reference, or with another attribute first
    rows, columns, valid = _references(buffer, owners + 6)
    if not valid or np.any(np.diff(rows * 16_384 + columns) <= 0):
        return None  # rows or cells out of order, or two values in one cell
    held_is_value = is_value[is_held]
    number = held_is_value & ~_typed(buffer, opening.end(), end, tags, owners)
    wanted = (rows >= first_row) & (columns <= width)
    text_ends = np.zeros(len(held), dtype=np.int64)
    text_ends[held_is_value] = value_ends
    filled_number = np.flatnonzero(wanted & number & (text_ends > held + 3))  # <v></v> is an empty cell
    others = np.flatnonzero(wanted & ~number).tolist()
    elements: list[ElementTree.Element] = []
    if others:
        declarations = b" ".join(_NAMESPACE_DECLARATION.findall(xml[:opening.start()]))
        cut = [xml[owners[index]: xml.index(b"</c>", owners[index]) + 4] for index in others]
        elements = list(ElementTree.fromstring(b"<sheetData " + declarations + b">" + b"".join(cut) + b"</sheetData>"))
    return _ScannedCells(rows[filled_number], columns[filled_number], held[filled_number] + 3,
                         text_ends[filled_number], [(int(rows[index]), int(columns[index]), element)
                                                    for index, element in zip(others, elements, strict=True)])


def _references(buffer: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Row and column numbers of the cell references (``AB12"``) that begin at ``starts``, and whether
    every one of them is a reference: one to three letters, one to seven digits, the closing quote."""
    first, second, third = buffer[starts], buffer[starts + 1], buffer[starts + 2]
    second_letter = (second >= ord("A")) & (second <= ord("Z"))
    third_letter = second_letter & (third >= ord("A")) & (third <= ord("Z"))
    columns = first.astype(np.int64) - (ord("A") - 1)
    columns = np.where(second_letter, columns * 26 + second - (ord("A") - 1), columns)
    columns = np.where(third_letter, columns * 26 + third - (ord("A") - 1), columns)
    digits = starts + 1 + second_letter + third_letter
    rows = np.zeros(len(starts), dtype=np.int64)
    n_digits = np.zeros(len(starts), dtype=np.int64)
    reading = np.ones(len(starts), dtype=bool)
    for position in range(_MAX_REFERENCE_DIGITS + 1):
        byte = buffer[digits + position]
        reading &= (byte >= ord("0")) & (byte <= ord("9"))
        rows = np.where(reading, rows * 10 + byte - ord("0"), rows)
        n_digits += reading
    valid = bool(np.all((first >= ord("A")) & (first <= ord("Z")) & (n_digits >= 1)
                        & (n_digits <= _MAX_REFERENCE_DIGITS) & (buffer[digits + n_digits] == _QUOTE)))
    return rows, columns, valid


def _typed(buffer: np.ndarray, start: int, end: int, tags: np.ndarray, owners: np.ndarray) -> np.ndarray:
    """For each of the cell tags at ``owners``, whether it has a ``t`` attribute other than ``t="n"`` (a
    ``t`` written otherwise, with spaces around its ``=`` say, counts as one: such a cell is parsed)."""
    letters_t = np.flatnonzero(buffer[start:end] == ord("t")) + start
    after, then, value, closing = (buffer[letters_t + offset] for offset in (1, 2, 3, 4))
    attributes = _is_space(buffer[letters_t - 1]) & ((after == _EQUALS) | _is_space(after))
    number = (after == _EQUALS) & ((then == _QUOTE) | (then == _APOSTROPHE)) & (value == ord("n")) & (closing == then)
    typed_tags = tags[np.searchsorted(tags, letters_t[attributes & ~number]) - 1]  # the tag each stands in
    if not typed_tags.size:
        return np.zeros(len(owners), dtype=bool)
    found = np.minimum(np.searchsorted(typed_tags, owners), len(typed_tags) - 1)
    return typed_tags[found] == owners


@dataclass
class SeriesColumns:
    """The data rows of a time-series sheet, from its first data row to the row before the first empty
    or blank cell in column A, a column at a time (0-based ``index``): ``values(index)`` is a float array
    when the column holds a number in every row, else the tuple of its values (``None`` where empty);
    ``has_values(index)`` whether it holds anything."""

    length: int
    numbers: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
    """For each column, its numbers: their rows (offsets from the first data row) and where their texts
    lie in ``source``."""
    source: bytes
    others: list[dict[int, Any]]
    """For each column, its other values by row offset."""

    @classmethod
    def from_cells(cls, xml: bytes, scanned: _ScannedCells, others: dict[tuple[int, int], Any], first_row: int,
                   width: int) -> SeriesColumns:
        in_a = np.sort(np.concatenate([scanned.rows[scanned.columns == 1], np.array(
            [row for (row, column), value in others.items() if column == 1 and not _blank(value)], dtype=np.int64)]))
        gaps = np.flatnonzero(in_a != first_row + np.arange(len(in_a)))
        length = int(gaps[0]) if gaps.size else len(in_a)
        offsets = scanned.rows - first_row
        kept = offsets < length
        numbers = [(offsets[chosen], scanned.text_starts[chosen], scanned.text_ends[chosen])
                   for chosen in (kept & (scanned.columns == index + 1) for index in range(width))]
        other_values = [{row - first_row: value for (row, column), value in others.items()
                         if column == index + 1 and row - first_row < length and value is not None}
                        for index in range(width)]
        return cls(length, numbers, xml, other_values)

    @classmethod
    def from_rows(cls, rows: list[tuple], width: int) -> SeriesColumns:
        """From the rows as openpyxl would give them."""
        data = []
        for row in rows:
            if not row or _blank(row[0]):
                break
            data.append(row)
        others = [{offset: row[index] for offset, row in enumerate(data) if index < len(row) and row[index] is not None}
                  for index in range(width)]
        none = np.zeros(0, dtype=np.int64)
        return cls(len(data), [(none, none, none)] * width, b"", others)

    def has_values(self, index: int) -> bool:
        return bool(len(self.numbers[index][0]) or self.others[index])

    def values(self, index: int) -> np.ndarray | tuple:
        offsets, starts, ends = self.numbers[index]
        numbers = map(float, map(self.source.__getitem__, map(slice, starts.tolist(), ends.tolist())))
        if not self.others[index] and len(offsets) == self.length:
            return np.fromiter(numbers, dtype=float, count=self.length)
        column: list[Any] = [None] * self.length
        for offset, number in zip(offsets.tolist(), numbers, strict=True):
            column[offset] = number
        for offset, value in self.others[index].items():
            column[offset] = value
        return tuple(column)


def _is_space(byte: np.ndarray) -> np.ndarray:
    return (byte == _SPACE) | (byte == ord("\t")) | (byte == ord("\n")) | (byte == ord("\r"))


def _blank(value: Any) -> bool:
    return value is None or (isinstance(value, str) and not value.strip())
