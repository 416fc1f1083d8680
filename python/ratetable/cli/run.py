"""``ratetable run CONFIG.toml``: a closed-loop run from a user config (schema: docs/closed_loop.md)."""

from __future__ import annotations

__all__ = ["register", "run"]

ORDER = 11


def register(sub) -> None:
    from ratetable.cli.demo import add_job_options

    from ratetable.config.schema import SECTIONS

    sections = ", ".join(f"[{s}]" for s in SECTIONS)
    p = sub.add_parser("run", help="closed-loop run from a TOML config",
                       description=f"Run the closed loop described by CONFIG.toml (sections {sections}; unknown "
                                   "keys are errors) and write a run folder like 'ratetable demo', streamed as the "
                                   "run goes. Ctrl-C stops at the end of the current period, keeps the folder "
                                   "(marked interrupted, with the summary of the part run) and exits 130.")
    p.add_argument("config", metavar="CONFIG.toml", help="run config")
    add_job_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ratetable.config.loader import load_config
    from ratetable.compose import run_job

    res = run_job(load_config(args.config), args.out, plots=False if args.no_plots else None,
                  progress=not args.no_progress, fmu_path=args.fmu)
    return 130 if res.summary["state"] == "interrupted" else 0
