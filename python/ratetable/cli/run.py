"""``ratetable run CONFIG.toml``: a closed-loop run from a user config (schema: docs/closed_loop.md)."""

from __future__ import annotations

__all__ = ["register", "run"]

ORDER = 11


def register(sub) -> None:
    from ratetable.cli.demo import add_job_options

    p = sub.add_parser("run", help="closed-loop run from a TOML config",
                       description="Run the closed loop described by CONFIG.toml (sections [run], [loop], "
                                   "[controller], [sensors], [fusion], [reference], [disturbance], [plant]; unknown "
                                   "keys are errors) and write a run folder like 'ratetable demo'.")
    p.add_argument("config", metavar="CONFIG.toml", help="run config")
    add_job_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ratetable.config.loader import load_config
    from ratetable.compose import run_job

    res = run_job(load_config(args.config), args.out, plots=False if args.no_plots else None,
                  progress=not args.no_progress)
    return 130 if res.summary["state"] == "interrupted" else 0
