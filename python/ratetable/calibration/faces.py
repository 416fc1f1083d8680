"""Grouping prism readings into faces by the prism's nominal face angles.

A polygon prism of ``N`` faces has its faces at ``theta_0 + j 2 pi / N``.
Each reading belongs to the nominal face nearest to its logged angle, taken
on the circle, so logged angles that differ by a rounding (``15.0`` and
``15.00001`` deg) or straddle 0/360 deg (``359.99999`` and ``0.0``) are one
face.  ``N`` comes from the metadata line ``# faces = N`` (``synth-prism``
writes it) or, without one, is inferred from the logged angles: around the
circle, the smallest gap between distinct angles that is at least 1 % of
the largest gap is taken as one pitch (a face's own logged angles differ by
far less; the largest gap may span missing faces), and ``N = round(2 pi /
median of the gaps within 50 % of it)``.  ``theta_0`` is the
circular mean of ``N a`` divided by ``N``.  Every reading must lie within
:data:`MAX_FACE_OFFSET` pitches of its nominal face, else the grouping is
refused (with the offending angle named) rather than guessed.

The face's angle is the angle most of its readings were logged at (a tie:
the one nearest the nominal angle), so clean data keep their angles exactly.  :meth:`FaceGrouping.describe` says how
``N`` was found and which distinct logged angles were merged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ratetable.errors import ConfigError
from ratetable.units import rad_to_deg

__all__ = ["FaceGrouping", "group_faces", "MAX_FACE_OFFSET"]

#: Largest distance of a logged angle from its nominal face, in face pitches.
MAX_FACE_OFFSET = 0.1
#: Merged faces listed by :meth:`FaceGrouping.describe` before it only counts the rest.
_LIST_MERGED = 8

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class FaceGrouping:
    """Readings grouped by nominal face.

    Attributes
    ----------
    count : int
        Nominal number of faces ``N``.
    pitch, zero : float
        Face pitch ``2 pi / N`` and nominal angle of the first face, in ``[0, pitch)`` [rad].
    how : str
        Where ``N`` came from (``"metadata 'faces = 24'"`` or ``"inferred from the logged angles"``).
    groups : tuple of (float, ndarray)
        ``(face angle [rad], errors [rad])`` per face with readings, sorted by angle.
    merged : tuple of (float, tuple of float)
        ``(face angle, distinct logged angles)`` [rad] of every face whose
        readings were logged at more than one angle.
    """

    count: int
    pitch: float
    zero: float
    how: str
    groups: tuple
    merged: tuple

    def describe(self) -> list[str]:
        """Lines for the user: the face count and its source, and what was merged."""
        lines = [f"faces: {len(self.groups)} with readings of {self.count} nominal (pitch "
                 f"{rad_to_deg(self.pitch):.6g} deg, {self.how})"]
        for face, logged in self.merged[:_LIST_MERGED]:
            lines.append(f"merged into face {rad_to_deg(face):.6g} deg: readings logged at "
                         + ", ".join(f"{rad_to_deg(a):.8g}" for a in logged) + " deg")
        if len(self.merged) > _LIST_MERGED:
            lines.append(f"... and {len(self.merged) - _LIST_MERGED} more faces logged at several angles")
        return lines

    def as_dict(self) -> dict:
        """JSON-ready (degrees)."""
        return {"count": self.count, "pitch_deg": float(rad_to_deg(self.pitch)),
                "zero_deg": float(rad_to_deg(self.zero)), "how": self.how,
                "merged": [{"face_deg": float(rad_to_deg(f)), "logged_deg": [float(rad_to_deg(a)) for a in lg]}
                           for f, lg in self.merged]}


def _count_from_metadata(meta: dict, source: str) -> int | None:
    raw = meta.get("faces")
    if raw is None:
        return None
    try:
        n = int(raw)
    except ValueError:
        raise ConfigError(f"{source}: metadata faces = {raw!r} is not a whole number of prism faces") from None
    if n < 1:
        raise ConfigError(f"{source}: metadata faces = {raw!r} must be >= 1")
    return n


def _infer_count(u: np.ndarray) -> int:
    """Face count from the distinct logged angles ``u`` (sorted, in [0, 2 pi))."""
    if u.size == 1:
        return 1
    # circular gaps between neighbouring distinct angles (the last one wraps through 0)
    gaps = np.diff(np.append(u, u[0] + TWO_PI))
    # gaps between faces: the smallest gap of at least 1 % of the largest (the largest may span
    # missing faces; a face's own logged angles differ by far less), and those within 50 % of it
    p0 = float(gaps[gaps >= 0.01 * gaps.max()].min())
    pitch = float(np.median(gaps[(gaps >= 0.5 * p0) & (gaps <= 1.5 * p0)]))
    return max(1, int(round(TWO_PI / pitch)))


def group_faces(face: np.ndarray, error: np.ndarray, *, metadata: dict | None = None,
                source: str = "<memory>") -> FaceGrouping:
    """Group readings by nominal face (see the module docstring).

    Parameters
    ----------
    face, error : ndarray, shape (n,)
        Logged face angle [rad, in [0, 2 pi)] and error [rad] of each reading.
    metadata : dict, optional
        The file's ``key = value`` lines; ``faces`` gives the face count.
    source : str
        File name, for messages.

    Raises
    ------
    ConfigError
        A reading farther than ``MAX_FACE_OFFSET`` pitches from every nominal
        face (naming its angle, the face count and where it came from).
    """
    face = np.mod(np.asarray(face, dtype=float), TWO_PI)
    error = np.asarray(error, dtype=float)
    n_meta = _count_from_metadata(metadata or {}, source)
    u = np.unique(face)
    if n_meta is not None:
        n, how = n_meta, f"metadata 'faces = {n_meta}'"
    else:
        n, how = _infer_count(u), "inferred from the logged angles; state '# faces = N' to fix it"
    pitch = TWO_PI / n
    # theta_0 = arg(mean exp(i N a)) / N: the common offset of all faces, wrap-around included
    z = np.mean(np.exp(1j * n * face))
    zero = float(np.mod(np.angle(z) / n, pitch)) if abs(z) > 0 else 0.0
    r = (face - zero) / pitch
    k = np.rint(r)
    off = (r - k) * pitch              # logged - nominal [rad]
    bad = np.abs(off) > MAX_FACE_OFFSET * pitch
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ConfigError(
            f"{source}: a reading logged at {rad_to_deg(face[j]):.8g} deg is {rad_to_deg(abs(off[j])):.4g} deg "
            f"from the nearest face of a {n}-face prism (pitch {rad_to_deg(pitch):.6g} deg, {how}); "
            f"more than {MAX_FACE_OFFSET:g} pitch: state the face count as '# faces = N' or check the angles")
    idx = np.mod(k.astype(np.int64), n)
    groups, merged = [], []
    for j in np.unique(idx):
        sel = idx == j
        logged, first, count = np.unique(face[sel], return_index=True, return_counts=True)
        # the angle most readings were logged at; a tie goes to the one nearest the nominal angle
        dist = np.abs(off[sel][first])
        angle = float(logged[np.lexsort((dist, -count))[0]])
        if logged.size > 1:
            merged.append((angle, tuple(float(a) for a in logged)))
        groups.append((angle, error[sel]))
    order = np.argsort([g[0] for g in groups], kind="stable")
    groups = tuple(groups[i] for i in order)
    merged.sort(key=lambda m: m[0])
    return FaceGrouping(n, pitch, zero, how, groups, tuple(merged))
