"""``ratetable calibrate-encoder``: per-face error laws and dA0 from prism data.

Reads the prism CSV (docs/calibration.md), runs
:func:`ratetable.calibration.analyse_prism` and writes faces.csv,
harmonics.csv, summary.json (with the FMU's ``enc_A[k]``, ``enc_B[k]`` in
rad) and figure1.png into ``--out``.  A folder that already holds any of
these is refused unless ``--force`` (then, with ``--no-plot``, the old
figure1.png is removed so that no figure of another dataset is left beside
the new tables).
"""

from __future__ import annotations

__all__ = ["register", "run"]

ORDER = 41


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate-encoder",
        help="analyse prism + autocollimator encoder data (Pearson per face, dA0 harmonics, Figure 1)",
        description="Per prism face: normal and 2-component polygaussian fits, BIC choice of K, Pearson "
                    "chi-square of each law, critical value and verdict; the systematic error dA0(phi) as "
                    "a harmonic series; CSV tables, summary.json and figure1.png in --out.",
    )
    p.add_argument("data", metavar="DATA.csv", help="prism data: columns face_deg, error_arcsec")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--alpha", type=float, default=0.05, help="significance of the Pearson tests (default 0.05)")
    p.add_argument("--harmonics", type=int, default=4, help="harmonics of dA0 (default 4, as the FMU)")
    p.add_argument("--resolution", type=float, default=None,
                   help="reading step [arcsec] to align Pearson bins (default: the file's "
                        "'# resolution_arcsec = ...' line, else none)")
    p.add_argument("--max-components", type=int, default=3, help="largest K of the BIC choice (default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the EM starts (default 0)")
    p.add_argument("--no-plot", action="store_true", help="skip figure1.png")
    p.add_argument("--force", action="store_true",
                   help="replace the outputs of an earlier run in --out (a stale figure1.png is removed "
                        "with --no-plot)")
    p.set_defaults(func=run)


OUTPUTS = ("faces.csv", "harmonics.csv", "summary.json", "figure1.png")


def run(args) -> int:
    import math
    import sys
    import time

    from ratetable.calibration import analyse_prism, read_prism_csv, write_outputs
    from ratetable.cli._outputs import check_dir, check_seed, wrote
    from ratetable.errors import ConfigError
    from ratetable.units import arcsec_to_rad, rad_to_arcsec

    if not 0.0 < args.alpha < 1.0:
        raise ConfigError(f"--alpha must be in (0, 1), got {args.alpha!r}")
    if args.harmonics < 0:
        raise ConfigError(f"--harmonics must be >= 0, got {args.harmonics}")
    if args.max_components < 2:
        raise ConfigError(f"--max-components must be >= 2, got {args.max_components}")
    check_seed(args.seed)
    res_rad = None
    if args.resolution is not None:
        if not (math.isfinite(args.resolution) and args.resolution >= 0):
            raise ConfigError(f"--resolution must be >= 0 arcsec, got {args.resolution!r}")
        res_rad = arcsec_to_rad(args.resolution)  # 0: no alignment, overriding the file's metadata
    t0 = time.perf_counter()
    out = check_dir(args.out, OUTPUTS, force=args.force, inputs=[args.data], create=False)
    data = read_prism_csv(args.data)
    res = analyse_prism(
        data, alpha=args.alpha, n_harmonics=args.harmonics, resolution=res_rad,
        max_components=args.max_components, seed=args.seed, progress=sys.stderr.isatty(),
    )
    paths = write_outputs(res, data, out, plot=not args.no_plot)
    for p in paths.values():
        wrote(p)
    stale = out / "figure1.png"
    if args.no_plot and stale.exists():  # only reachable with --force: never leave another dataset's figure
        stale.unlink()
    h = res.harmonics
    nn = int(res.non_normal.sum())
    npoly = sum(1 for f in res.faces if f.poly_test is not None and f.poly_test.reject)
    print(f"{args.data}: {len(res.faces)} faces, {sum(f.n for f in res.faces)} readings "
          f"in {time.perf_counter() - t0:.1f} s")
    print(f"  normal law rejected at {nn} faces, polygaussian rejected at {npoly} (alpha {res.alpha:g})")
    for line in res.describe():  # face grouping (what was merged) and the law labels
        print(f"  {line}")
    for k in range(h.n_harmonics):
        print(f"  k={k + 1}: A={rad_to_arcsec(h.A[k]):+.4f} +- {rad_to_arcsec(h.A_se[k]):.4f} arcsec, "
              f"B={rad_to_arcsec(h.B[k]):+.4f} +- {rad_to_arcsec(h.B_se[k]):.4f} arcsec")
    print(f"  c0={rad_to_arcsec(h.c0):+.4f} arcsec; series chi2={h.chi2:.1f} on {h.dof} dof (p={h.p_value:.3g})")
    for name, p in paths.items():
        print(f"  {name}: {p}")
    return 0
