"""``ratetable synth-prism``: synthetic prism + autocollimator encoder calibration data.

The truth is an encoder grade (default the 0.3-arcsec encoder, whose
random error is bimodal outside 60-115 and 270-345 deg, after the paper's
Figure 1); ``--bimodal-faces`` replaces that pattern by an explicit face
list.  The truth goes into the CSV's ``#`` header and into
``DATA.truth.json`` beside it; neither is overwritten without ``--force``.  Arguments in arcsec/deg are converted to SI
here (the edge).
"""

from __future__ import annotations

import math

from ratetable.errors import ConfigError

__all__ = ["register", "run"]

ORDER = 40


def _floats(name: str, text: str, n: int) -> tuple[float, ...]:
    items = [t.strip() for t in text.split(",")]
    try:
        vals = tuple(float(t) for t in items)
    except ValueError:
        raise ConfigError(f"{name}: {text!r} is not a comma-separated list of numbers") from None
    if not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"{name}: {text!r} holds a value that is not a finite number")
    if len(vals) > n:
        raise ConfigError(f"{name}: at most {n} values, got {len(vals)} in {text!r}")
    return vals + (0.0,) * (n - len(vals))


def register(sub) -> None:
    p = sub.add_parser(
        "synth-prism",
        help="generate synthetic prism calibration data from a stated truth",
        description="Readings error = dA0(face) + offset + e(face) + autocollimator noise, e from the "
                    "encoder's random law at the face (normal or bimodal polygaussian). Writes the CSV "
                    "(format: docs/calibration.md) with the truth in its '#' header, and DATA.truth.json.",
    )
    p.add_argument("--out", required=True, metavar="DATA.csv", help="CSV file to write")
    p.add_argument("--faces", type=int, default=72, help="number of prism faces (default 72)")
    p.add_argument("--repeats", type=int, default=200, help="readings per face (default 200)")
    p.add_argument("--bimodal-faces", default=None, metavar="SPEC",
                   help="faces with a bimodal law: indices and ranges '0-11,24', 'all' or 'none' "
                        "(default: the encoder grade's own sectors, after the paper's Figure 1)")
    p.add_argument("--encoder", default="encoder-0.3as", help="encoder grade (default encoder-0.3as)")
    p.add_argument("--harmonics-a", default=None, metavar="A1,A2,A3,A4",
                   help="cosine amplitudes of dA0 [arcsec] (default: the grade's)")
    p.add_argument("--harmonics-b", default=None, metavar="B1,B2,B3,B4",
                   help="sine amplitudes of dA0 [arcsec] (default: the grade's)")
    p.add_argument("--offset", type=float, default=0.0, help="prism zero c0 [arcsec] (default 0)")
    p.add_argument("--sigma-ac", type=float, default=0.02, help="autocollimator noise std [arcsec] (default 0.02)")
    p.add_argument("--resolution", type=float, default=0.0,
                   help="autocollimator reading step [arcsec] (default 0: none)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite an existing DATA.csv and its truth JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses

    import numpy as np

    from ratetable.calibration.analysis import MIN_READINGS
    from ratetable.calibration.synth import PrismTruth, parse_face_list, truth_path, with_bimodal_faces, write_synth
    from ratetable.cli._outputs import check_file, check_seed, wrote
    from ratetable.sensors.grades import EncoderGrade, get_grade
    from ratetable.units import arcsec_to_rad

    enc = get_grade(args.encoder)
    if not isinstance(enc, EncoderGrade):
        raise ConfigError(f"--encoder {args.encoder!r} is a {type(enc).__name__}, not an encoder grade")
    if args.faces < 10:
        raise ConfigError(f"--faces must be >= 10 (a 4-harmonic fit needs 10 faces), got {args.faces}")
    if args.repeats < MIN_READINGS:
        raise ConfigError(f"--repeats must be >= {MIN_READINGS} (the readings per face calibrate-encoder's "
                          f"Pearson tests need), got {args.repeats}")
    check_seed(args.seed)
    for name in ("sigma_ac", "resolution"):
        v = getattr(args, name)
        if not (np.isfinite(v) and v >= 0):
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 0, got {v!r}")
    if not math.isfinite(args.offset):
        raise ConfigError(f"--offset must be a finite number [arcsec], got {args.offset!r}")
    if args.harmonics_a is not None:
        enc = dataclasses.replace(enc, harmonics_A=tuple(arcsec_to_rad(v) for v in _floats("--harmonics-a", args.harmonics_a, 4)))
    if args.harmonics_b is not None:
        enc = dataclasses.replace(enc, harmonics_B=tuple(arcsec_to_rad(v) for v in _floats("--harmonics-b", args.harmonics_b, 4)))
    if args.bimodal_faces is not None:
        enc = with_bimodal_faces(enc, args.faces, parse_face_list(args.bimodal_faces, args.faces))
    truth = PrismTruth(
        encoder=enc,
        faces=args.faces,
        repeats=args.repeats,
        autocollimator_sigma=arcsec_to_rad(args.sigma_ac),
        resolution=arcsec_to_rad(args.resolution),
        offset=arcsec_to_rad(args.offset),
    )
    out = check_file(args.out, force=args.force)
    check_file(truth_path(out), force=args.force, option="--out (truth JSON)")
    csv_path, json_path = write_synth(truth, out, seed=args.seed)
    wrote(csv_path)
    wrote(json_path)
    n_bi = int(truth.bimodal().sum())
    print(f"{csv_path}: {args.faces} faces x {args.repeats} readings, {n_bi} bimodal faces (seed {args.seed})")
    print(f"{json_path}: truth")
    return 0
