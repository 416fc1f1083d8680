"""Polygon-prism + autocollimator calibration data of an angle encoder.

File format (CSV, UTF-8):

- optional comment lines starting with ``#`` (metadata: prism, instrument,
  date; ``synth-prism`` writes its truth summary there).  Comment lines of
  the form ``# key = value`` are metadata; the analysis reads
  ``resolution_arcsec`` (the autocollimator's reading step) from there;
- a header line naming at least the columns ``face_deg`` and
  ``error_arcsec`` (other columns, e.g. ``repeat``, are allowed and ignored);
- one row per reading: the prism face's nominal angle [deg, 0 <= a < 360]
  and the encoder error measured at that face [arcsec] (encoder reading
  minus the prism/autocollimator reference).  Many repeats per face.

Inside, angles and errors are SI (rad).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ratetable.errors import ConfigError, shown
from ratetable.units import arcsec_to_rad, deg_to_rad, rad_to_arcsec, rad_to_deg

__all__ = ["PrismData", "read_prism_csv", "write_prism_csv", "REQUIRED_COLUMNS"]

REQUIRED_COLUMNS = ("face_deg", "error_arcsec")


@dataclass(frozen=True)
class PrismData:
    """Readings of a prism calibration.

    Attributes
    ----------
    face : ndarray, shape (n,)
        Nominal face angle of each reading [rad], in [0, 2 pi).
    error : ndarray, shape (n,)
        Encoder error of each reading [rad].
    source : str
        File name or description, for messages.
    comments : tuple of str
        Comment lines of the file (without the leading '#').
    """

    face: np.ndarray
    error: np.ndarray
    source: str = "<memory>"
    comments: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        f = np.asarray(self.face, dtype=float).ravel()
        e = np.asarray(self.error, dtype=float).ravel()
        if f.shape != e.shape or f.size == 0:
            raise ConfigError(f"{self.source}: face and error must be non-empty and of equal length")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(e))):
            raise ConfigError(f"{self.source}: face and error must be finite")
        object.__setattr__(self, "face", np.mod(f, 2 * math.pi))
        object.__setattr__(self, "error", e)

    def metadata(self) -> dict[str, str]:
        """``key = value`` comment lines as a dict (values as written, stripped)."""
        out = {}
        for c in self.comments:
            key, sep, value = c.partition("=")
            if sep and key.strip() and " " not in key.strip():
                out[key.strip()] = value.strip()
        return out

    def faces(self) -> list[tuple[float, np.ndarray]]:
        """``(face angle [rad], errors [rad])`` per nominal face, sorted (:func:`ratetable.calibration.faces.group_faces`)."""
        from ratetable.calibration.faces import group_faces

        return list(group_faces(self.face, self.error, metadata=self.metadata(), source=self.source).groups)


def read_prism_csv(path: str | Path) -> PrismData:
    """Read a prism calibration CSV (format in the module docstring).

    A UTF-8 byte-order mark (Excel's "CSV UTF-8") is accepted.  Errors name
    the line and column and quote at most the start of a long value.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read prism data ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}): is this a prism CSV?") from exc
    comments = []
    body_start = None
    for i, line in enumerate(lines):
        if line.startswith("#"):
            comments.append(line[1:].strip())
        elif line.strip():
            body_start = i
            break
    if body_start is None:
        raise ConfigError(f"{path}: no header line (expected columns {', '.join(REQUIRED_COLUMNS)})")
    if "\0" in lines[body_start]:
        raise ConfigError(f"{path}:{body_start + 1}: NUL bytes in the header line: is this a prism CSV?")
    reader = csv.reader(lines[body_start:])
    try:
        header = [h.strip() for h in next(reader)]
    except csv.Error as exc:
        raise ConfigError(f"{path}:{body_start + 1}: header is not CSV ({exc})") from None
    dup = sorted({h for h in header if header.count(h) > 1 and h in REQUIRED_COLUMNS})
    if dup:
        raise ConfigError(f"{path}:{body_start + 1}: column(s) {', '.join(dup)} appear more than once")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise ConfigError(f"{path}:{body_start + 1}: header {shown(header, 120)} lacks column(s) "
                          f"{', '.join(missing)}")
    jf, je = header.index("face_deg"), header.index("error_arcsec")
    face, err = [], []
    rows = iter(reader)
    while True:
        before = reader.line_num
        lineno = body_start + before + 1  # file line of the next row
        try:
            row = next(rows)
        except StopIteration:
            break
        except csv.Error as exc:
            raise ConfigError(f"{path}:{lineno}: not CSV ({exc})") from None
        if reader.line_num > before + 1:  # a quoted field ran over several lines
            raise ConfigError(f"{path}:{lineno}: a quoted field runs over lines {lineno}-"
                              f"{body_start + reader.line_num} (unterminated quote?)")
        if not row or all(not c.strip() for c in row) or row[0].startswith("#"):
            continue
        if len(row) != len(header):
            raise ConfigError(f"{path}:{lineno}: {len(row)} fields, header has {len(header)}")
        vals = []
        for col, j in (("face_deg", jf), ("error_arcsec", je)):
            try:
                v = float(row[j])
            except ValueError:
                raise ConfigError(
                    f"{path}:{lineno}: column {j + 1} ({col}): {shown(row[j].strip())} is not a number"
                ) from None
            if not math.isfinite(v):
                raise ConfigError(f"{path}:{lineno}: column {j + 1} ({col}): {shown(row[j].strip())} is not finite")
            vals.append(v)
        a, e = vals
        if not 0.0 <= a < 360.0:
            raise ConfigError(f"{path}:{lineno}: column {jf + 1} (face_deg): {a!r} outside [0, 360)")
        face.append(a)
        err.append(e)
    if not face:
        raise ConfigError(f"{path}: no data rows")
    return PrismData(deg_to_rad(np.array(face)), arcsec_to_rad(np.array(err)), str(path), tuple(comments))


def write_prism_csv(data: PrismData, path: str | Path, *, decimals: int = 4) -> Path:
    """Write ``data`` in the prism CSV format (errors rounded to ``decimals`` arcsec digits)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", encoding="utf-8", newline="") as fh:
            for c in data.comments:
                fh.write(f"# {c}\n")
            fh.write("face_deg,error_arcsec\n")
            for a, e in zip(rad_to_deg(data.face), rad_to_arcsec(data.error)):
                fh.write(f"{a:.6f},{e:.{decimals}f}\n")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write prism data ({exc.strerror})") from exc
    return path


