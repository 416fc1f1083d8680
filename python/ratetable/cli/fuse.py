"""``ratetable fuse``: fuse a file of per-sensor rate estimates.

Formats (readings CSV, sensors TOML, estimates CSV) are documented in
:mod:`ratetable.fusion.io` and docs/fusion.md.  The block is the same one
that runs in the loop: readings from a hardware log and from a simulation
are fused identically.
"""

from __future__ import annotations

import time

__all__ = ["register", "run"]

ORDER = 40


def register(sub) -> None:
    p = sub.add_parser("fuse", help="fuse per-sensor rate estimates (CSV) by LSQ, ML or posterior mean",
                       description="Read READINGS.csv (column t [s] and one column per sensor with its rate "
                                   "estimate [rad/s]) and SENSORS.toml (each sensor's error law), fuse every "
                                   "row and write ESTIMATES.csv (t, w, 95 % interval, flags, per-sensor status "
                                   "and residual).")
    p.add_argument("readings", metavar="READINGS.csv")
    p.add_argument("--sensors", required=True, metavar="SENSORS.toml", help="sensor error laws")
    p.add_argument("--method", choices=("ml", "lsq", "pm"), default="pm",
                   help="ml: maximum likelihood; lsq: inverse-variance weighting; pm: posterior mean (default, "
                        "the minimum-error equivariant estimator)")
    p.add_argument("--out", required=True, metavar="ESTIMATES.csv",
                   help="estimates to write (never over an input; an existing file only with --force)")
    p.add_argument("--force", action="store_true", help="overwrite an existing ESTIMATES.csv")
    p.set_defaults(func=run)


def run(args) -> int:
    from ratetable.cli._outputs import check_file, wrote
    from ratetable.fusion import make_fusion
    from ratetable.fusion.io import read_readings, read_sensors, write_estimates

    check_file(args.out, force=args.force, inputs=[args.readings, args.sensors])
    sensors, opts = read_sensors(args.sensors)
    block = make_fusion(args.method, sensors, gate=opts["gate"])
    t, y, scales = read_readings(args.readings, block.names)
    t0 = time.perf_counter()
    est = block.fuse(y, scales)
    dt = time.perf_counter() - t0
    write_estimates(args.out, t, est)
    wrote(args.out)
    n_gated = int(((est.flags & 1) != 0).sum())
    n_nan = int((~(est.w == est.w)).sum())
    print(f"{args.out}: {len(est)} samples fused by {args.method} in {dt:.3f} s; "
          f"{n_gated} with a gated reading, {n_nan} without estimate")
    return 0
