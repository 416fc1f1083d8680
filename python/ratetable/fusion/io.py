"""File formats of ``ratetable fuse``: sensors (TOML), readings and estimates (CSV).

Sensors TOML
------------
One table per sensor under ``[sensors.<name>]``; ``<name>`` is the readings
column.  Keys:

* ``law``: ``"normal"`` (``mu``, ``sigma``), ``"uniform_normal"`` (``d``,
  ``sigma``, optional ``loc``) or ``"polygaussian"`` (``weights``,
  ``means``, ``sigmas``: arrays of equal length); every value in rad/s;
* ``kind``: ``"rate"`` (``y = w + e``, default) or ``"magnitude"``
  (``y = |w| + e``, the centripetal accelerometer);
* ``degraded``: ``true`` leaves the sensor out of every sample (default false).

An optional ``[fusion]`` table sets ``gate`` (tail probability of the
consistency gate, default 1e-9).  Unknown keys are errors (a typo must not
silently fall back to a default).

Readings CSV
------------
Header row, then one row per sample.  Column ``t`` [s] and one column per
sensor of the TOML (its rate estimate [rad/s]); columns in any order;
extra columns are errors unless named ``<sensor>.scale`` (a positive factor
stretching that sensor's law for that row, e.g. the centripetal law's
``1/|w|`` growth).  An empty cell, ``nan`` or ``NA`` is a missing reading.
Lines starting with ``#`` are comments.  Both files may start with a UTF-8
byte-order mark.

Estimates CSV
-------------
Columns ``t, w, lo, hi, loglik, flags`` then ``status.<sensor>`` and
``residual.<sensor>`` per sensor: rates in rad/s, ``lo``/``hi`` the 95 %
interval (likelihood interval for ML, posterior interval for PM,
+-1.96 sigma for LSQ), ``flags`` the sample's flags joined by ``|``
(``gated``, ``ambiguous``, ``no_data``, ``missing``), status one of ``used``,
``missing``, ``degraded``, ``gated``.
"""

from __future__ import annotations

import csv
import math
import tomllib
from pathlib import Path

import numpy as np

from ratetable.errors import ConfigError, RateTableError, shown
from ratetable.fusion.model import FLAG_NAMES, KINDS, STATUS_NAMES, BatchEstimate, SensorModel
from ratetable.stats import Normal, PolyGaussian, UniformNormal

__all__ = ["read_sensors", "read_readings", "write_estimates", "LAWS"]

#: Law name -> (class, required keys, optional keys with defaults).
LAWS = {
    "normal": (Normal, ("mu", "sigma"), {}),
    "uniform_normal": (UniformNormal, ("d", "sigma"), {"loc": 0.0}),
    "polygaussian": (PolyGaussian, ("weights", "means", "sigmas"), {}),
}
_SENSOR_KEYS = {"law", "kind", "degraded"}
_MISSING = {"", "nan", "na", "NaN", "NA", "NAN"}


def read_sensors(path: str | Path) -> tuple[list[SensorModel], dict]:
    """Sensor models and fusion options from a sensors TOML file.

    Returns
    -------
    sensors : list of SensorModel
        In file order.
    options : dict
        ``{"gate": float}``.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # -sig: a UTF-8 BOM is accepted
    except FileNotFoundError:
        raise ConfigError(f"{path}: sensors file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the sensors file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}): is this a sensors TOML?") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
    unknown = set(doc) - {"sensors", "fusion"}
    if unknown:
        raise ConfigError(f"{path}: unknown top-level key(s) {sorted(unknown)}; expected [sensors.<name>], [fusion]")
    sec = doc.get("sensors")
    if not isinstance(sec, dict) or not sec:
        raise ConfigError(f"{path}: no [sensors.<name>] tables")
    sensors = []
    for name, tab in sec.items():
        where = f"{path}: sensors.{name}"
        if not isinstance(tab, dict):
            raise ConfigError(f"{where}: must be a table, got {shown(tab)}")
        law_name = tab.get("law")
        if law_name not in LAWS:
            raise ConfigError(f"{where}.law: must be one of {sorted(LAWS)}, got {shown(law_name)}")
        cls, req, opt = LAWS[law_name]
        allowed = _SENSOR_KEYS | set(req) | set(opt)
        bad = sorted(set(tab) - allowed)
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {bad} for law {law_name!r}; allowed: {sorted(allowed)}")
        miss = [k for k in req if k not in tab]
        if miss:
            raise ConfigError(f"{where}: law {law_name!r} needs key(s) {miss}")
        args = []
        for k in req + tuple(opt):
            v = tab.get(k, opt.get(k))
            ok = (isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)) \
                if law_name == "polygaussian" else (isinstance(v, (int, float)) and not isinstance(v, bool))
            if not ok:
                want = "an array of numbers" if law_name == "polygaussian" else "a number"
                raise ConfigError(f"{where}.{k}: must be {want} [rad/s], got {shown(v)}")
            args.append(v)
        try:
            law = cls(*args)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        kind = tab.get("kind", "rate")
        if kind not in KINDS:
            raise ConfigError(f"{where}.kind: must be one of {KINDS}, got {kind!r}")
        deg = tab.get("degraded", False)
        if not isinstance(deg, bool):
            raise ConfigError(f"{where}.degraded: must be true or false, got {deg!r}")
        sensors.append(SensorModel(str(name), law, kind=kind, degraded=deg))
    opts = {"gate": 1e-9}
    fus = doc.get("fusion", {})
    if not isinstance(fus, dict):
        raise ConfigError(f"{path}: [fusion] must be a table")
    bad = sorted(set(fus) - {"gate"})
    if bad:
        raise ConfigError(f"{path}: fusion: unknown key(s) {bad}; allowed: ['gate']")
    if "gate" in fus:
        g = fus["gate"]
        if not (isinstance(g, (int, float)) and not isinstance(g, bool) and 0 < g < 0.5):
            raise ConfigError(f"{path}: fusion.gate: must be a number in (0, 0.5), got {g!r}")
        opts["gate"] = float(g)
    return sensors, opts


def read_readings(path: str | Path, names) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Times, readings and optional law scales from a readings CSV.

    Parameters
    ----------
    path : path-like
    names : sequence of str
        Sensor names (the block's column order).

    Returns
    -------
    t : numpy.ndarray, shape (N,)
    y : numpy.ndarray, shape (N, n)
        NaN for missing cells.
    scales : numpy.ndarray, shape (N, n), or None
        1 where a sensor has no scale column.
    """
    path = Path(path)
    names = list(names)
    try:
        fh = open(path, newline="", encoding="utf-8-sig")  # -sig: a UTF-8 BOM (Excel's "CSV UTF-8") is accepted
    except FileNotFoundError:
        raise ConfigError(f"{path}: readings file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the readings ({exc.strerror or exc})") from None
    try:
        with fh:
            return _read_rows(path, fh, names)
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}): is this a readings CSV?") from None


def _csv_rows(path, fh):
    """``(line, row)`` of the non-comment rows; CSV errors (NUL bytes, huge fields) name the line."""
    reader = csv.reader(fh)
    while True:
        line = reader.line_num + 1
        try:
            r = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise ConfigError(f"{path}:{line}: not CSV ({exc})") from None
        if reader.line_num > line:
            raise ConfigError(f"{path}:{line}: a quoted field runs over lines {line}-{reader.line_num} "
                              f"(unterminated quote?)")
        if r and not r[0].lstrip().startswith("#"):
            yield line, r


def _read_rows(path, fh, names):
    """Parse the rows of an open readings CSV (see :func:`read_readings`)."""
    rows = _csv_rows(path, fh)
    try:
        line0, header = next(rows)
    except StopIteration:
        raise ConfigError(f"{path}: empty file (need a header with 't' and {names})") from None
    header = [h.strip() for h in header]
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise ConfigError(f"{path}:{line0}: duplicate column(s) {shown(dup, 120)}")
    if "t" not in header:
        raise ConfigError(f"{path}:{line0}: no column 't' [s] in header {shown(header, 120)}")
    missing = [n for n in names if n not in header]
    if missing:
        raise ConfigError(f"{path}:{line0}: no column for sensor(s) {missing} (sensors file names {names})")
    scale_cols = {n: f"{n}.scale" for n in names if f"{n}.scale" in header}
    extra = [h for h in header if h not in set(names) | {"t"} | set(scale_cols.values())]
    if extra:
        raise ConfigError(f"{path}:{line0}: unknown column(s) {shown(extra, 120)}; expected 't', {names} "
                          f"and optional '<sensor>.scale'")
    col = {h: j for j, h in enumerate(header)}
    t, y, sc = [], [], []
    for line, r in rows:
        if len(r) != len(header):
            raise ConfigError(f"{path}:{line}: {len(r)} fields, header has {len(header)}")
        t.append(_number(path, line, "t", r[col["t"]], missing_ok=False))
        y.append([_number(path, line, n, r[col[n]]) for n in names])
        if scale_cols:
            row = []
            for n in names:
                v = _number(path, line, scale_cols[n], r[col[scale_cols[n]]]) if n in scale_cols else 1.0
                if not (v > 0):  # NaN fails too
                    raise ConfigError(f"{path}:{line}: column {scale_cols[n]!r}: scale must be > 0, "
                                      f"got {shown(r[col[scale_cols[n]]])}")
                row.append(v)
            sc.append(row)
    if not t:
        raise ConfigError(f"{path}: no data rows after the header")
    return np.array(t), np.array(y, dtype=float).reshape(len(t), len(names)), (np.array(sc) if sc else None)


def _number(path, line, key, text, missing_ok=True) -> float:
    s = text.strip()
    if s in _MISSING:
        if missing_ok:
            return math.nan
        raise ConfigError(f"{path}:{line}: column {key!r}: value missing")
    try:
        v = float(s)
    except ValueError:
        raise ConfigError(f"{path}:{line}: column {key!r}: not a number: {shown(text)}") from None
    if not missing_ok and not math.isfinite(v):
        raise ConfigError(f"{path}:{line}: column {key!r}: must be finite, got {shown(text)}")
    return v


def write_estimates(path: str | Path, t: np.ndarray, est: BatchEstimate) -> None:
    """Write fused estimates as CSV (format in the module docstring)."""
    path = Path(path)
    names = list(est.names)
    header = ["t", "w", "lo", "hi", "loglik", "flags"] + [f"status.{n}" for n in names] + \
        [f"residual.{n}" for n in names]
    try:
        fh = open(path, "w", newline="")
    except OSError as exc:
        raise RateTableError(f"{path}: cannot write estimates: {exc}") from None
    with fh:
        wr = csv.writer(fh)
        wr.writerow(header)
        for i in range(len(est)):
            flags = "|".join(nm for bit, nm in FLAG_NAMES.items() if int(est.flags[i]) & bit)
            wr.writerow([repr(float(t[i])), repr(float(est.w[i])), repr(float(est.lo[i])), repr(float(est.hi[i])),
                         repr(float(est.loglik[i])), flags]
                        + [STATUS_NAMES[int(c)] for c in est.status[i]]
                        + [repr(float(v)) for v in est.residual[i]])
