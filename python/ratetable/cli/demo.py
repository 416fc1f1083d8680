"""``ratetable demo``: the bundled scenario (spin up to 1 deg/s, hold, then 0.01 deg/s) in closed loop."""

from __future__ import annotations

__all__ = ["register", "run"]

ORDER = 10


def add_job_options(p) -> None:
    """Options shared by ``demo`` and ``run``."""
    p.add_argument("--out", default=None, metavar="DIR",
                   help="parent folder of the run folder <timestamp>_<name>/ (default: [run] out, 'runs')")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--fmu", default=None, metavar="PATH",
                   help="table FMU to run (as [source] fmu; used as given, never rebuilt or written)")


def register(sub) -> None:
    p = sub.add_parser("demo", help="closed-loop demo: 0 -> 1 deg/s -> 0.01 deg/s with virtual sensors",
                       description="Run the bundled scenario (ratetable/data/demo.toml): PI rate loop at "
                                   "1 kHz on the gyro against the table FMU with virtual sensor errors; "
                                   "print the rate error per segment and write a run folder "
                                   "(recording.csv, config.toml, summary.json, PNG plots).")
    add_job_options(p)
    p.add_argument("--print-config", action="store_true",
                   help="print the demo config (a starting point for 'ratetable run') and exit")
    p.set_defaults(func=run)


def run(args) -> int:
    from ratetable.config.loader import demo_text, load_demo
    from ratetable.compose import run_job

    if args.print_config:
        print(demo_text(), end="")
        return 0
    res = run_job(load_demo(), args.out, plots=False if args.no_plots else None, progress=not args.no_progress,
                  fmu_path=args.fmu)
    return 130 if res.summary["state"] == "interrupted" else 0
