"""``ratetable replay RUN_DIR``: re-run a run's estimator on its recorded frames and compare.

The run's resolved config (``RUN_DIR/config.toml``) is run again with
``[source] kind = "recorded"`` on the folder's frames (all of them, or up
to the last complete chunk of a run cut short), into a new run folder
``<out>/<stamp>_<name>-replay/``; the replayed ``w_est`` (and ``phi_est``, the
angle estimate of an estimator that has one) is then compared sample by sample
with the live one.  Identical means bit for bit.
"""

from __future__ import annotations

__all__ = ["register", "run"]

ORDER = 12


def register(sub) -> None:
    p = sub.add_parser("replay", help="re-run a run's estimator on its recorded frames; compare with the live one",
                       description="Re-run the estimator of RUN_DIR's config on RUN_DIR's recorded frames "
                                   "([source] kind = 'recorded'), write the replay as a new run folder and "
                                   "compare its w_est with the live w_est sample by sample (bit for bit). Works "
                                   "on a folder cut short by a crash, up to its last complete chunk. Exit code "
                                   "0: identical; 1: they differ; 2: bad input.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder (written by 'ratetable run' or 'demo')")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="parent folder of the replay's run folder (default: RUN_DIR's parent)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses
    from pathlib import Path

    import numpy as np

    from ratetable.compose import run_job
    from ratetable.config.loader import load_config
    from ratetable.errors import ConfigError
    from ratetable.runfolder import RunFolder

    src = RunFolder(args.run_dir)
    cfg_path = Path(args.run_dir) / "config.toml"
    if not cfg_path.is_file():
        raise ConfigError(f"{args.run_dir}: no config.toml to replay")
    cfg = load_config(cfg_path)
    rows = src.rows
    if rows < 2:
        raise ConfigError(f"{args.run_dir}: {rows} frames recorded ({src.state}); nothing to replay")
    dt = 1.0 / cfg.loop["rate"]
    run_cfg = dict(cfg.run, name=f"{cfg.run['name']}-replay", duration=rows * dt, plots=False)
    source = dict(cfg.source, kind="recorded", recording=str(Path(args.run_dir).resolve()), fmu="")
    loop = dict(cfg.loop, feedback="w_est")  # the estimator always runs; the recorded motion ignores the commands
    rcfg = dataclasses.replace(cfg, run=run_cfg, source=source, loop=loop, plant={})
    out = args.out if args.out is not None else str(Path(args.run_dir).resolve().parent)
    print(f"replaying {rows} frames of {args.run_dir} ({src.state}) through the recorded table")
    res = run_job(rcfg, out, plots=False, progress=not args.no_progress)
    if "w_est" not in src.columns:
        print(f"the live run had no fused estimate (feedback = {cfg.loop['feedback']!r}): the replay's is in "
              f"{res.run_dir}; nothing to compare")
        return 0
    code = 0
    for col in ("w_est", "phi_est"):
        if col == "phi_est" and col not in src.columns:
            continue
        live = np.concatenate([b[col] for b in src.batches()])
        again = np.concatenate([b[col] for b in res.recording.batches()])
        n = min(live.size, again.size)
        same = np.array_equal(live[:n], again[:n]) and live.size == again.size
        if same:
            print(f"{col}: {n} samples, bit-identical to the live run")
            continue
        bad = np.flatnonzero(live[:n] != again[:n])
        k = int(bad[0]) if bad.size else n
        print(f"{col} differs: {bad.size} of {n} samples (first at sample {k}"
              + (f": live {live[k]!r}, replay {again[k]!r}" if bad.size else f"; lengths {live.size} vs {again.size}")
              + ")")
        code = 1
    return code
