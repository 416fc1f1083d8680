"""Encoder calibration analysis: per-face error laws and the systematic error.

Readings are grouped into faces by the prism's nominal face angles
(:func:`ratetable.calibration.faces.group_faces`: face count from the
``# faces = N`` metadata or inferred, wrap-around at 0/360 deg, merged
logged angles reported).  For each face:

1. a normal law by maximum likelihood and a polygaussian law with the
   paper's N = 2 components by EM; BIC over K = 1..``max_components``
   is reported alongside as independent evidence of multimodality;
2. Pearson's chi-square of the readings against each law (bins with at
   least 5 expected counts, degrees of freedom reduced by the fitted
   parameters: 2 for the normal, 5 for the 2-component mixture), the
   critical value at ``alpha`` and the verdict.  A face is flagged
   *non-normal* when the normal law is rejected (the paper's criterion for
   Figure 1);
3. the face's law (:attr:`FaceResult.law`) needs both kinds of evidence:
   ``polygaussian`` only where the normal law is rejected *and* BIC picks
   K >= 2 (and the mixture is accepted; ``neither`` if it is rejected too);
   everywhere else ``normal``.  Pearson alone rejects a truly normal face
   with probability ``alpha``, so over 24-72 faces it flags 1.2-3.6 normal
   faces (P[at least one] = 71-97 % at 0.05); requiring BIC's K >= 2 as
   well brings the false label rate down to what docs/calibration.md
   states (measured on synthetic prisms);
4. the systematic error at the face: the polygaussian's weighted mean, the
   MSE-optimal point estimate the paper uses.  For an ML mixture fit it
   equals the sample mean, so its standard error is ``std / sqrt(n)``
   whatever the law.

Then the systematic error ``dA0(phi)`` is fitted across faces as a harmonic
series (weighted least squares on the per-face estimates with their
standard errors; :mod:`ratetable.calibration.harmonics`) in the FMU's
convention: ``error = encoder reading - true angle = dA0(phi) + n``,
``dA0 = sum_k enc_A[k] cos(k phi) + enc_B[k] sin(k phi)`` (plus the prism
zero ``c0``, fitted and reported separately).

A face where every EM start for K = 2 degenerates (a collapsing component)
gets no polygaussian law: its mixture columns are NaN and the verdict
``"n/a"``, with the reason kept; nothing is silently replaced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ratetable.calibration.faces import FaceGrouping, group_faces
from ratetable.calibration.harmonics import HarmonicFit, fit_harmonics
from ratetable.calibration.prism import PrismData
from ratetable.errors import ConfigError
from ratetable.stats import Normal, PearsonResult, PolyGaussian, pearson_test, select_components

__all__ = ["FaceResult", "CalibrationResult", "analyse_prism", "MIN_READINGS"]

#: Fewest readings per face the analysis accepts: the 2-component Pearson
#: test needs k - 1 - 5 >= 1 degrees of freedom with >= 5 expected per bin
#: (k = 10 bins for n = 50).
MIN_READINGS = 50


@dataclass(frozen=True)
class FaceResult:
    """Analysis of one face; angles and errors in rad.

    Attributes
    ----------
    face : float
        Nominal face angle [rad].
    n : int
        Number of readings.
    mean, std : float
        Sample mean and (ddof=1) standard deviation [rad].
    normal : Normal
        ML normal law.
    normal_test : PearsonResult
        Pearson test against it.
    poly : PolyGaussian or None
        2-component EM law (None if every start degenerated).
    poly_test : PearsonResult or None
        Pearson test against it.
    bic_components : int
        K in 1..max_components with the smallest BIC.
    note : str
        Why ``poly`` is missing, else empty.
    """

    face: float
    n: int
    mean: float
    std: float
    normal: Normal
    normal_test: PearsonResult
    poly: PolyGaussian | None
    poly_test: PearsonResult | None
    bic_components: int
    note: str = ""

    @property
    def non_normal(self) -> bool:
        """True when Pearson rejects the normal law at this face."""
        return self.normal_test.reject

    @property
    def systematic(self) -> float:
        """Point estimate of the systematic error: the mixture's weighted mean [rad]."""
        return self.poly.mean() if self.poly is not None else self.mean

    @property
    def systematic_se(self) -> float:
        """Standard error of :attr:`systematic`, ``std / sqrt(n)`` [rad]."""
        return self.std / math.sqrt(self.n)

    @property
    def multimodal(self) -> bool:
        """Both tests see a second component: Pearson rejects the normal law and BIC picks K >= 2."""
        return self.normal_test.reject and self.bic_components >= 2

    @property
    def law(self) -> str:
        """The face's law: ``"polygaussian"`` where :attr:`multimodal` and the mixture is
        accepted, ``"neither"`` where :attr:`multimodal` and the mixture is rejected (or
        missing), else ``"normal"`` (also where Pearson alone rejects the normal law:
        without BIC's K >= 2 that is the test's size, ``alpha`` of normal faces)."""
        if not self.multimodal:
            return "normal"
        if self.poly_test is not None and not self.poly_test.reject:
            return "polygaussian"
        return "neither"


@dataclass(frozen=True)
class CalibrationResult:
    """Whole analysis.

    Attributes
    ----------
    faces : tuple of FaceResult
        Per face, sorted by angle.
    harmonics : HarmonicFit
        Fitted ``dA0`` series [rad].
    alpha : float
        Significance level of the Pearson tests.
    resolution : float or None
        Reading step used to align Pearson bins [rad].
    source : str
        Data file name.
    """

    faces: tuple[FaceResult, ...]
    harmonics: HarmonicFit
    alpha: float
    resolution: float | None
    source: str
    settings: dict = field(default_factory=dict)
    grouping: FaceGrouping | None = None

    def describe(self) -> list[str]:
        """Lines for the user: the face grouping and the law counts with the labelling rule."""
        lines = self.grouping.describe() if self.grouping is not None else []
        laws = [f.law for f in self.faces]
        lines.append(f"laws: {laws.count('polygaussian')} polygaussian, {laws.count('normal')} normal, "
                     f"{laws.count('neither')} neither (polygaussian only where Pearson rejects the normal law "
                     f"at alpha {self.alpha:g} and BIC picks K >= 2)")
        return lines

    @property
    def angles(self) -> np.ndarray:
        return np.array([f.face for f in self.faces])

    @property
    def non_normal(self) -> np.ndarray:
        return np.array([f.non_normal for f in self.faces])

    def fmu_params(self) -> dict[str, float]:
        """``enc_A[k]``, ``enc_B[k]`` [rad] for the FMU (k = 1..4)."""
        return self.harmonics.fmu_params(4)

    def face_law(self, i: int) -> PolyGaussian:
        """Identified random-error law at face ``i`` [rad], centred on the fitted series.

        The 2-component mixture at a :attr:`FaceResult.multimodal` face (law
        ``polygaussian`` or ``neither``), else the normal law, shifted by ``-(c0 + dA0(face))`` so that
        ``reading = phi + dA0(phi) + n`` with ``n`` from this law.
        """
        f = self.faces[i]
        shift = -float(self.harmonics(f.face))
        if f.multimodal and f.poly is not None:
            return f.poly.shifted(shift)
        n = f.normal.shifted(shift)
        return PolyGaussian((1.0,), (n.mu,), (n.sigma,))

    def encoder_grade(self, name: str = "calibrated", *, quantum: float = 0.0):
        """The calibration as an :class:`~ratetable.sensors.grades.EncoderGrade`.

        Harmonics from the fit (the series must have at most 4, the FMU's
        count); random law: per face, :meth:`face_law` on a sector one face
        pitch wide centred on the face, so virtual sensors and the fusion
        block can use the identified laws.
        """
        from ratetable.sensors.angular_law import AngularLaw, Sector
        from ratetable.sensors.grades import EncoderGrade

        h = self.harmonics
        if h.n_harmonics > 4:
            raise ConfigError(f"{self.source}: {h.n_harmonics} harmonics fitted, the encoder model takes 4")
        pad = (0.0,) * (4 - h.n_harmonics)
        phi = self.angles
        # sector boundaries halfway between neighbouring faces (faces need not be equally spaced)
        nxt = np.roll(phi, -1) + np.where(np.arange(phi.size) == phi.size - 1, 2 * math.pi, 0.0)
        prv = np.roll(phi, 1) - np.where(np.arange(phi.size) == 0, 2 * math.pi, 0.0)
        sectors = tuple(
            Sector(0.5 * (prv[i] + phi[i]), 0.5 * (phi[i] + nxt[i]), self.face_law(i)) for i in range(phi.size)
        )
        return EncoderGrade(
            name=name,
            random_law=AngularLaw(default=self.face_law(0), sectors=sectors),
            harmonics_A=tuple(float(v) for v in h.A) + pad,
            harmonics_B=tuple(float(v) for v in h.B) + pad,
            quantum=quantum,
            source=f"ratetable calibrate-encoder on {self.source}",
        )


def _analyse_face(face, x, *, alpha, resolution, max_components, n_starts, seed, source) -> FaceResult:
    n = x.size
    where = f"{source}: face {math.degrees(face):.6g} deg"
    if n < MIN_READINGS:
        raise ConfigError(f"{where}: {n} readings, need at least {MIN_READINGS} for the Pearson tests")
    if float(np.ptp(x)) == 0.0:
        raise ConfigError(f"{where}: all {n} readings are equal ({x[0]!r} rad): no error law to fit")
    normal = Normal.fit(x)
    ntest = pearson_test(x, normal, alpha=alpha, resolution=resolution)
    # one EM per K; K = 2 is the paper's polygaussian, BIC picks among all K
    sel = select_components(x, max_components=max(2, max_components), n_starts=n_starts, rng=seed)
    two = [r for r in sel.results if r.dist.n_components == 2]
    poly = two[0].dist if two else None
    note = "" if two else "every EM start for K=2 degenerated (a component collapsed)"
    ptest = pearson_test(x, poly, alpha=alpha, resolution=resolution) if poly is not None else None
    return FaceResult(
        face=face,
        n=n,
        mean=float(np.mean(x)),
        std=float(np.std(x, ddof=1)),
        normal=normal,
        normal_test=ntest,
        poly=poly,
        poly_test=ptest,
        bic_components=sel.best.dist.n_components,
        note=note,
    )


def analyse_prism(
    data: PrismData,
    *,
    alpha: float = 0.05,
    n_harmonics: int = 4,
    resolution: float | None = None,
    max_components: int = 3,
    n_starts: int = 4,
    seed: int = 0,
    progress: bool = False,
) -> CalibrationResult:
    """Analyse prism calibration readings.

    Parameters
    ----------
    data : PrismData
        Readings [rad].
    alpha : float
        Significance of the Pearson tests (the paper: 0.05).
    n_harmonics : int
        Harmonics of the ``dA0`` series (the FMU takes 4).
    resolution : float, optional
        Reading step [rad]; Pearson bins are then aligned to reading levels.
        0: no alignment.  None: taken from the data's ``resolution_arcsec``
        metadata if present and positive, else no alignment.
    max_components : int
        Largest K tried by the BIC selection.
    n_starts : int
        EM starts per K.
    seed : int
        Seed of the EM starts (the analysis is deterministic).
    progress : bool
        Show a tqdm bar over faces.

    Raises
    ------
    ConfigError
        Too few faces for the series, or too few readings at a face (the
        message names the file and the face).
    """
    if resolution is None:
        meta = data.metadata().get("resolution_arcsec")
        if meta is not None:
            from ratetable.units import arcsec_to_rad

            try:
                r = float(meta)
            except ValueError:
                raise ConfigError(f"{data.source}: metadata resolution_arcsec = {meta!r} is not a number") from None
            resolution = arcsec_to_rad(r) if r > 0 else None
    elif not (math.isfinite(resolution) and resolution >= 0):
        raise ConfigError(f"resolution must be >= 0, got {resolution!r}")
    elif resolution == 0:
        resolution = None
    grouping = group_faces(data.face, data.error, metadata=data.metadata(), source=data.source)
    groups = list(grouping.groups)
    if len(groups) < 2 * n_harmonics + 2:
        raise ConfigError(
            f"{data.source}: {len(groups)} faces cannot determine {n_harmonics} harmonics "
            f"(need {2 * n_harmonics + 2}); lower --harmonics"
        )
    it = groups
    if progress:
        from tqdm import tqdm

        it = tqdm(groups, desc="faces", unit="face")
    faces = tuple(
        _analyse_face(
            a, x, alpha=alpha, resolution=resolution, max_components=max_components,
            n_starts=n_starts, seed=seed, source=data.source,
        )
        for a, x in it
    )
    phi = np.array([f.face for f in faces])
    y = np.array([f.systematic for f in faces])
    se = np.array([f.systematic_se for f in faces])
    harm = fit_harmonics(phi, y, n_harmonics, sigma=se)
    settings = {"alpha": alpha, "n_harmonics": n_harmonics, "max_components": max_components,
                "n_starts": n_starts, "seed": seed}
    return CalibrationResult(faces, harm, float(alpha), resolution, data.source, settings, grouping)
