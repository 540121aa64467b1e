"""ArduPilot dataflash (``.bin``) records as numpy arrays, fast enough for a long flight.

The format is pymavlink's :mod:`pymavlink.DFReader`'s (the reference): records ``0xA3 0x95
TYPE payload``, each TYPE's length, field types and names given by an ``FMT`` record, units and
multipliers by ``UNIT``, ``MULT`` and ``FMTU``. Iterating DFReader's messages costs tens of
microseconds each; here the record headers are found with numpy, the records are followed from
one to the next by their lengths (jumping over runs where each record ends where the next
begins, so Python steps only where the chain breaks: junk, a stray header inside a payload, a
cut), and each type's records are read at once with a structured dtype built from its FMT.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fdid.errors import DataError

log = logging.getLogger(__name__)

HEAD1, HEAD2 = 0xA3, 0x95
FMT_TYPE, FMT_LEN = 0x80, 89
_FMT_BODY = struct.Struct("<BB4s16s64s")

# DFReader's FORMAT_TO_STRUCT as numpy types; the characters with a scale of their own
_NP: dict[str, str | tuple[str, tuple[int]]] = {
    "a": ("<i2", (32,)),
    "b": "i1",
    "B": "u1",
    "g": "<f2",
    "h": "<i2",
    "H": "<u2",
    "i": "<i4",
    "I": "<u4",
    "f": "<f4",
    "d": "<f8",
    "n": "S4",
    "N": "S16",
    "Z": "S64",
    "c": "<i2",
    "C": "<u2",
    "e": "<i4",
    "E": "<u4",
    "L": "<i4",
    "M": "u1",
    "q": "<i8",
    "Q": "<u8",
}
CHAR_SCALE = {"c": 0.01, "C": 0.01, "e": 0.01, "E": 0.01, "L": 1e-7}


@dataclass
class DfFormat:
    """One FMT record: the layout of a message type, and its FMTU unit and multiplier ids."""

    type: int
    name: str
    length: int
    format: str
    columns: tuple[str, ...]
    dtype: np.dtype
    unit_ids: str = ""
    mult_ids: str = ""


def _text(b: bytes) -> str:
    return b.split(b"\0", 1)[0].decode("ascii", "replace")


def _parse_fmt(body: bytes) -> DfFormat | None:
    """An FMT record's payload → its format, or None where it is not a plausible one (a stray
    header inside another record's payload)."""
    ftype, length, name_b, fmt_b, cols_b = _FMT_BODY.unpack(body)
    name, fmt, cols = _text(name_b), _text(fmt_b), _text(cols_b)
    if not name or not name.isascii() or not all(c.isalnum() or c == "_" for c in name):
        return None
    if not fmt or any(c not in _NP for c in fmt):
        return None
    columns = tuple(cols.split(",")) if cols else ()
    if len(columns) != len(fmt):
        return None
    names = [c if c and c not in columns[:i] else f"_{i}" for i, c in enumerate(columns)]
    dtype = np.dtype([(n, _NP[c]) for n, c in zip(names, fmt, strict=True)])
    if dtype.itemsize + 3 != length:
        return None
    return DfFormat(ftype, name, length, fmt, tuple(names), dtype)


class DataflashLog:
    """The records of one dataflash log, by message name, with the log's units.

    ``truncated`` is true when the last record is cut; ``junk_bytes`` counts bytes that belong
    to no record (corruption, padding)."""

    def __init__(self, data: bytes, name: str = "log") -> None:
        self.name = name
        self._buf = np.frombuffer(data, np.uint8)
        self.formats: dict[int, DfFormat] = {}
        self.by_name: dict[str, DfFormat] = {}
        self.units: dict[str, str] = {}
        self.mults: dict[str, float] = {}
        self.truncated = False
        self.junk_bytes = 0
        self._offsets: dict[int, np.ndarray] = {}
        self._scan()
        self._read_units()

    # --- structure ---------------------------------------------------------------------------
    def _scan(self) -> None:
        buf, n = self._buf, len(self._buf)
        if n < 3:
            raise DataError(f"{self.name}: empty or too short to be a dataflash log")
        cand = np.flatnonzero((buf[:-2] == HEAD1) & (buf[1:-1] == HEAD2))
        types = buf[cand + 2]
        for pos in cand[(types == FMT_TYPE) & (cand + FMT_LEN <= n)]:
            f = _parse_fmt(bytes(buf[pos + 3 : pos + FMT_LEN]))
            if f is None:
                continue
            old = self.formats.get(f.type)
            if old is not None and old.length != f.length:
                log.warning(
                    "%s: type %d (%s) redefined with another length: ignored",
                    self.name,
                    f.type,
                    f.name,
                )
                continue
            self.formats[f.type] = f
            self.by_name.setdefault(f.name, f)
        if not self.formats:
            raise DataError(f"{self.name}: not an ArduPilot dataflash log (no FMT records)")
        lengths = np.zeros(256, np.int64)
        for t, f in self.formats.items():
            lengths[t] = f.length
        lens = lengths[types]
        pos = cand[lens > 0]
        typ = types[lens > 0]
        end = pos + lengths[typ]
        if len(pos) == 0:
            raise DataError(f"{self.name}: no records")
        # successor of each record: the first known header at or after its end
        succ = np.searchsorted(pos, end, side="left")
        breaks = np.flatnonzero(succ != np.arange(1, len(pos) + 1))
        keep = np.zeros(len(pos), bool)
        k, junk = 0, int(pos[0])
        while k < len(pos):
            b = (
                int(breaks[np.searchsorted(breaks, k)])
                if breaks.size and breaks[-1] >= k
                else len(pos) - 1
            )
            keep[k : b + 1] = True
            junk += int(np.sum(pos[k + 1 : b + 1] - end[k:b]))
            nxt = int(succ[b])
            if nxt < len(pos):
                junk += int(pos[nxt] - end[b])
            k = nxt
        last = int(np.flatnonzero(keep)[-1])
        if end[last] > n:  # the file ends inside its last record: read up to there
            keep[last] = False
            self.truncated = True
            junk += n - int(pos[last])
        elif end[last] < n:
            junk += n - int(end[last])
        self.junk_bytes = junk
        pos, typ = pos[keep], typ[keep]
        order = np.argsort(typ, kind="stable")
        t_sorted = typ[order]
        bounds = np.flatnonzero(np.diff(t_sorted)) + 1
        for chunk in np.split(order, bounds):
            if len(chunk):
                self._offsets[int(typ[chunk[0]])] = pos[chunk]

    def _read_units(self) -> None:
        unit = self.records("UNIT")
        if unit is not None:
            for i, lab in zip(unit["Id"], unit["Label"], strict=True):
                self.units[chr(int(i) & 0xFF)] = _text(bytes(lab))
        mult = self.records("MULT")
        if mult is not None:
            for i, m in zip(mult["Id"], mult["Mult"], strict=True):
                # logged as doubles from floats: 7 significant digits, as DFReader rounds them
                self.mults[chr(int(i) & 0xFF)] = float(f"{float(m):.7g}")
        fmtu = self.records("FMTU")
        if fmtu is not None:
            for t, u, m in zip(fmtu["FmtType"], fmtu["UnitIds"], fmtu["MultIds"], strict=True):
                f = self.formats.get(int(t))
                if f is not None:
                    f.unit_ids, f.mult_ids = _text(bytes(u)), _text(bytes(m))

    # --- records -----------------------------------------------------------------------------
    def count(self, name: str) -> int:
        f = self.by_name.get(name)
        return 0 if f is None else len(self._offsets.get(f.type, ()))

    def records(self, name: str) -> np.ndarray | None:
        """Every ``name`` record in file order as a structured array of raw fields; None if the
        log has none."""
        f = self.by_name.get(name)
        if f is None:
            return None
        offs = self._offsets.get(f.type)
        if offs is None or len(offs) == 0:
            return None
        idx = offs[:, None] + np.arange(3, f.length)
        return np.ascontiguousarray(self._buf[idx]).view(f.dtype).reshape(-1)

    def offsets(self, name: str) -> np.ndarray:
        """File offsets of the ``name`` records (file order, for matching records up)."""
        f = self.by_name.get(name)
        return (
            np.zeros(0, np.int64) if f is None else self._offsets.get(f.type, np.zeros(0, np.int64))
        )

    def unit(self, name: str, column: str) -> str | None:
        """The unit FMTU gives a column (UNIT's label), None where the log says none."""
        f = self.by_name[name]
        i = f.columns.index(column)
        if i >= len(f.unit_ids):
            return None
        return self.units.get(f.unit_ids[i]) or None

    def scale(self, name: str, column: str) -> float:
        """What a raw value of the column is multiplied by to be in its unit: the format
        character's own scale (``c``, ``e``, ``L``: DFReader's) or else FMTU's multiplier."""
        f = self.by_name[name]
        i = f.columns.index(column)
        char_scale = CHAR_SCALE.get(f.format[i])
        if char_scale is not None:
            return char_scale
        if i < len(f.mult_ids):
            m = self.mults.get(f.mult_ids[i])
            if m is not None and m != 0.0 and math.isfinite(m):
                return m
        return 1.0

    def column(self, name: str, column: str, recs: np.ndarray) -> np.ndarray:
        """A column of ``recs`` (from :meth:`records`) in its unit, as float64."""
        return recs[column].astype(np.float64) * self.scale(name, column)

    def time_usec(self, name: str, recs: np.ndarray, column: str | None = None) -> np.ndarray:
        """The records' time in µs, from ``column`` or the message's ``TimeUS`` (``TimeMS`` in
        old logs), by the log's own unit and multiplier."""
        f = self.by_name[name]
        col = column or next((c for c in ("TimeUS", "TimeMS") if c in f.columns), None)
        if col is None:
            raise DataError(f"{self.name}: {name} has no time field")
        raw = recs[col].astype(np.int64)
        unit, i = self.unit(name, col), f.columns.index(col)
        mult = self.mults.get(f.mult_ids[i]) if i < len(f.mult_ids) else None
        if unit == "s" and mult:
            if abs(mult - 1e-6) < 1e-12:
                return raw
            return np.round(raw * (mult * 1e6)).astype(np.int64)
        return raw * 1000 if col == "TimeMS" else raw


def read_dataflash(path: str | Path) -> DataflashLog:
    """Parse a .bin file; an unreadable or foreign file is a DataError."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise DataError(f"{p}: cannot read ({e.strerror})") from None
    return DataflashLog(data, str(p))
