"""Profiles: piecewise steps/ramps and CSV series, sampled for the C core.

A profile is piecewise linear between its breakpoints (steps make jumps), so
the reference speed and position obtained from an acceleration profile are
integrated exactly (piecewise quadratic and cubic), not by quadrature.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["PiecewiseLinear", "from_segments", "from_samples", "unit_scale", "read_series_csv",
           "read_series_csv_lines", "CsvError", "MAX_CSV_BYTES", "csv_path"]

#: Largest CSV profile accepted (a 1 kHz series of a day is about 2 MB per column).
MAX_CSV_BYTES = 50 * 1024 * 1024


class CsvError(ValueError):
    """A CSV profile file that cannot be used; the message names the file and the line."""


_UNIT_SCALE = {
    "m/s^2": 1.0, "m/s": 1.0, "km/h": 1.0 / 3.6, "deg": math.pi / 180.0, "rad": 1.0,
    "scale": 1.0, "-": 1.0, "mu": 1.0,
}


def unit_scale(unit: str) -> float:
    """Factor that turns a value in ``unit`` into SI (``percent`` grade is handled by the caller)."""
    return _UNIT_SCALE[unit]


def csv_path(csv: str, base_dir: Path | None) -> Path:
    """A profile's CSV path: relative paths are relative to the scenario file (else the working directory)."""
    path = Path(csv).expanduser()
    if not path.is_absolute() and base_dir is not None:
        path = Path(os.path.normpath(base_dir / path))  # "scenarios/../data/x.csv" as data/x.csv
    return path


@dataclass(frozen=True)
class PiecewiseLinear:
    """A function linear between knots, right-continuous at jumps.

    Parameters
    ----------
    t : ndarray
        Knot abscissae, non-decreasing; a repeated knot is a jump.
    y : ndarray
        Values at the knots; for a repeated knot the first is the left limit and
        the second the right limit.
    """

    t: np.ndarray
    y: np.ndarray

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """Evaluate at ``s`` (right-continuous; constant beyond the ends)."""
        s = np.asarray(s, dtype=float)
        t, y = self.t, self.y
        i = np.searchsorted(t, s, side="right") - 1  # last knot <= s: right limit at jumps
        i = np.clip(i, 0, len(t) - 1)
        j = np.clip(i + 1, 0, len(t) - 1)
        dt = t[j] - t[i]
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(dt > 0, (s - t[i]) / np.where(dt > 0, dt, 1.0), 0.0)
        w = np.clip(w, 0.0, 1.0)
        out = y[i] + w * (y[j] - y[i])
        out = np.where(s < t[0], y[0], out)
        return np.where(s >= t[-1], y[-1], out)

    def integrate(self, s: np.ndarray, c0: float = 0.0, c1: float = 0.0,
                  t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Exact first and second integrals from ``t0`` (values c1 and c0 there).

        Returns
        -------
        I1, I2 : ndarray
            ``I1(s) = c1 + int_t0^s f``, ``I2(s) = c0 + int_t0^s I1`` at the
            points ``s >= t0``; outside its knots the function is held constant.
        """
        t, y = self.t, self.y
        if t0 < t[0]:
            t, y = np.concatenate([[t0], t]), np.concatenate([[y[0]], y])
        elif t0 > t[0]:
            keep = t > t0
            t = np.concatenate([[t0], t[keep]])
            y = np.concatenate([[float(self(np.array([t0]))[0])], y[keep]])
        # cumulative integrals at the knots (segments of zero length add nothing)
        dt = np.diff(t)
        seg1 = 0.5 * (y[:-1] + y[1:]) * dt
        I1k = np.concatenate([[c1], c1 + np.cumsum(seg1)])
        seg2 = I1k[:-1] * dt + dt * dt * (2.0 * y[:-1] + y[1:]) / 6.0
        I2k = np.concatenate([[c0], c0 + np.cumsum(seg2)])
        s = np.asarray(s, dtype=float)
        i = np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 1)
        h = s - t[i]
        last = i >= len(t) - 1
        jn = np.clip(i + 1, 0, len(t) - 1)
        d = np.where(last, 1.0, t[jn] - t[i])
        d = np.where(d > 0, d, 1.0)
        slope = np.where(last, 0.0, (y[jn] - y[i]) / d)
        y0 = y[i]
        I1 = I1k[i] + y0 * h + 0.5 * slope * h * h
        I2 = I2k[i] + I1k[i] * h + 0.5 * y0 * h * h + slope * h ** 3 / 6.0
        return I1, I2


def from_segments(base: float | None, segments: Sequence, scale: float = 1.0, offset: float = 0.0,
                  base_si: float | None = None) -> PiecewiseLinear:
    """Build the piecewise-linear function of a base value and step/ramp segments.

    A later segment overrides an earlier one where they overlap. Values are
    multiplied by ``scale`` (unit conversion to SI). ``base_si``, when given, is
    the value outside the segments already in SI units (it replaces ``base``).
    """
    starts = [float(s.start) for s in segments]
    ends = [float(s.end) for s in segments]
    bps = sorted(set(starts + ends))
    b_si = float(base_si) if base_si is not None else (float(base) + offset) * scale
    if not bps:
        return PiecewiseLinear(np.array([0.0]), np.array([b_si]))

    # value of the last segment that covers each breakpoint, just right (+) and just left (-) of it;
    # vectorised over breakpoints x segments (at most a few thousand each), same arithmetic as a loop
    st, en, B = np.array(starts), np.array(ends), np.array(bps)
    val = np.array([np.nan if s.value is None else float(s.value) for s in segments])
    fr = np.array([np.nan if s.value is not None else float(s.from_) for s in segments])
    to = np.array([np.nan if s.value is not None else float(s.to) for s in segments])
    nseg = len(segments)

    def values(side: str) -> np.ndarray:
        if side == "+":
            inside = (st[None, :] <= B[:, None]) & (B[:, None] < en[None, :])
        else:
            inside = (st[None, :] < B[:, None]) & (B[:, None] <= en[None, :])
        hit = inside.any(axis=1)
        j = nseg - 1 - np.argmax(inside[:, ::-1], axis=1)  # last covering segment
        w = (B - st[j]) / (en[j] - st[j])
        ramp = fr[j] + w * (to[j] - fr[j])
        v = np.where(np.isnan(val[j]), ramp, val[j])
        return np.where(hit, (v + offset) * scale, b_si)

    left, right = values("-"), values("+")
    ts, ys = [], []
    for b, lv, rv in zip(bps, left.tolist(), right.tolist()):
        if lv != rv:
            ts += [b, b]
            ys += [lv, rv]
        else:
            ts.append(b)
            ys.append(rv)
    return PiecewiseLinear(np.array(ts), np.array(ys))


#: Largest angle error of a percent grade's knots [rad] (1e-7 rad = 6e-6 deg).
PERCENT_GRADE_TOL_RAD = 1e-7
#: Most knots a percent profile may gain by densification.
MAX_PERCENT_KNOTS = 2_000_000


def percent_to_angle(f: PiecewiseLinear, tol_rad: float = PERCENT_GRADE_TOL_RAD) -> PiecewiseLinear:
    """A grade linear in percent between its knots, as a function linear in the angle [rad].

    atan(p/100) is not linear in p, so each piece is split until linear interpolation of
    the angle is within ``tol_rad`` of atan of the linear percent everywhere: the error of a
    piece of width du (u = p/100) is at most du^2/8 * max|atan''| <= 0.65 du^2/8.
    """
    t, y = np.asarray(f.t, dtype=float), np.asarray(f.y, dtype=float) / 100.0
    ts, ys = [t[:1]], [y[:1]]
    per = math.sqrt(0.65 / (8.0 * tol_rad))
    total = 1
    for i in range(len(t) - 1):
        du = abs(y[i + 1] - y[i])
        n = 1 if t[i + 1] == t[i] or du == 0.0 else int(math.ceil(du * per))
        total += n
        if total > MAX_PERCENT_KNOTS:
            raise ValueError(f"a grade in percent needs more than {MAX_PERCENT_KNOTS} knots; give it in deg or rad")
        w = np.arange(1, n) / n  # interior points; the piece's own end knot exactly
        if t[i + 1] > t[i]:
            ts.append(np.concatenate([np.minimum(t[i] + w * (t[i + 1] - t[i]), t[i + 1]), t[i + 1:i + 2]]))
            ys.append(np.concatenate([y[i] + w * (y[i + 1] - y[i]), y[i + 1:i + 2]]))
        else:
            ts.append(t[i + 1:i + 2])
            ys.append(y[i + 1:i + 2])
    tt, uu = np.concatenate(ts), np.concatenate(ys)
    return PiecewiseLinear(tt, np.arctan(uu))


def from_samples(t: np.ndarray, y: np.ndarray) -> PiecewiseLinear:
    """Piecewise-linear interpolant of samples (t strictly increasing)."""
    return PiecewiseLinear(np.asarray(t, dtype=float), np.asarray(y, dtype=float))


def read_series_csv(path: str | Path, value_column: str | None = None,
                    index_column: str = "t_s") -> tuple[np.ndarray, np.ndarray]:
    """Read a two-column series (``t_s`` or ``x_m`` and a value) with strict checks.

    Refused, with the file and line named: files over :data:`MAX_CSV_BYTES`,
    a byte-order mark, ``;`` or tab separators, decimal commas, empty cells, a
    header only (fewer than two data rows), non-numeric or non-finite cells, an
    index (time or position) that is not strictly increasing. CRLF line ends and
    ``#`` comment lines are accepted.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    value_column : str, optional
        Name of the value column; by default the only column besides the index.
    index_column : {"t_s", "x_m"}
        Name of the first (index) column: time [s] or position [m].

    Returns
    -------
    index, values : ndarray
    """
    x, v, _ = read_series_csv_lines(path, value_column, index_column)
    return x, v


#: Units a value column's name can state by its suffix (``v_kmh``, ``grade_pct``, ``mu``).
_COLUMN_UNITS = {"mps2": "m/s^2", "ms2": "m/s^2", "mps": "m/s", "ms": "m/s", "kmh": "km/h", "kph": "km/h",
                 "deg": "deg", "rad": "rad", "pct": "percent", "percent": "percent", "mu": "mu", "scale": "scale",
                 "m": "m", "1pm": "1/m"}


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def column_unit(name: str) -> str | None:
    """The unit a column name states by its last ``_`` part (``v_kmh`` -> ``km/h``), or None."""
    tail = name.strip().lower().rsplit("_", 1)[-1]
    # a unit written out in the name (v_km/h, a_m/s^2, grade_%) counts too
    spelled = {"km/h": "km/h", "m/s": "m/s", "m/s^2": "m/s^2", "m/s2": "m/s^2", "%": "percent"}
    return _COLUMN_UNITS.get(tail) or spelled.get(tail.strip("[]() "))


def read_series_csv_lines(path: str | Path, value_column: str | None = None,
                          index_column: str = "t_s", value_unit: str | None = None,
                          allowed_units: list[str] | None = None) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """:func:`read_series_csv`, with the file's line number of every row (for messages).

    With ``value_unit``, a value column whose name states another unit (``v_kmh`` for a
    profile in m/s) is refused: the file and the scenario disagree.
    """
    p = Path(path)
    what = "time" if index_column == "t_s" else "position"
    unit = "seconds" if index_column == "t_s" else "metres"
    try:
        if not p.is_file():
            raise CsvError(f"{p}: file not found" if not p.exists() else f"{p}: not a file")
        size = p.stat().st_size
        if size > MAX_CSV_BYTES:
            raise CsvError(f"{p}: {size} bytes is larger than the limit of {MAX_CSV_BYTES} bytes")
        raw = p.read_bytes()
    except OSError as exc:
        raise CsvError(f"{p}: cannot read the file: {exc.strerror or exc}") from None
    if raw.startswith(b"\xef\xbb\xbf"):
        raise CsvError(f"{p}:1: starts with a UTF-8 byte-order mark; save it as plain UTF-8")
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise CsvError(f"{p}: UTF-16 text (it starts with the byte-order mark {raw[:2].hex(' ').upper()}, as "
                       f"Excel's 'Unicode text' writes it); save it as UTF-8 CSV")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CsvError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    lines = [(n + 1, ln.rstrip("\r")) for n, ln in enumerate(text.split("\n"))]
    lines = [(n, ln) for n, ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise CsvError(f"{p}: empty file")
    n0, header = lines[0]
    if ";" in header or "\t" in header:
        raise CsvError(f"{p}:{n0}: separator must be ',' (found ';' or a tab)")
    cols = [c.strip() for c in header.split(",")]
    if index_column not in cols:
        raise CsvError(f"{p}:{n0}: header must have a '{index_column}' column ({what} in {unit}), got {cols}")
    if len(set(cols)) != len(cols):
        raise CsvError(f"{p}:{n0}: duplicate column names in the header {cols}")
    others = [c for c in cols if c != index_column]
    if value_column is None:
        if len(others) != 1:
            raise CsvError(f"{p}:{n0}: expected exactly one value column besides {index_column}, got {others}")
        value_column = others[0]
    if value_column not in cols:
        raise CsvError(f"{p}:{n0}: no column '{value_column}' (columns: {cols})")
    named = column_unit(value_column)
    if value_unit is not None and named is not None and named != value_unit:
        fix = (f"set unit = \"{named}\" in the scenario or rename the column" if named in (allowed_units or [named])
               else f"this profile takes {', '.join(allowed_units)}: is it the right file?")
        raise CsvError(f"{p}:{n0}: the column '{value_column}' names the unit {named}, but the profile's unit is "
                       f"'{value_unit}': {fix}")
    it, iv = cols.index(index_column), cols.index(value_column)
    if len(lines) < 3:
        raise CsvError(f"{p}: needs a header and at least two data rows, got {len(lines) - 1} row(s)")
    ts, vs, ns = [], [], []
    for n, ln in lines[1:]:
        if ";" in ln or "\t" in ln:
            raise CsvError(f"{p}:{n}: separator must be ',' (found ';' or a tab)")
        cells = [c.strip() for c in ln.split(",")]
        if len(cells) != len(cols):
            hint = " (decimal comma? use '.')" if len(cells) > len(cols) else ""
            raise CsvError(f"{p}:{n}: expected {len(cols)} cells, got {len(cells)}{hint}")
        for c in (cells[it], cells[iv]):
            if c == "":
                raise CsvError(f"{p}:{n}: empty cell")
        try:
            t, v = float(cells[it]), float(cells[iv])
        except ValueError:
            bad = [f"{cols[j]} = {cells[j][:40]!r}" for j in (it, iv) if not _is_number(cells[j])]
            raise CsvError(f"{p}:{n}: not a number: {', '.join(bad)}") from None
        if not (math.isfinite(t) and math.isfinite(v)):
            raise CsvError(f"{p}:{n}: NaN or infinite value")
        if ts and t <= ts[-1]:
            kind = "duplicate" if t == ts[-1] else "decreasing"
            raise CsvError(f"{p}:{n}: {what} must be strictly increasing ({kind} {index_column} = {t:g} after {ts[-1]:g})")
        ts.append(t)
        vs.append(v)
        ns.append(n)
    return np.array(ts), np.array(vs), ns
