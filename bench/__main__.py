"""Every benchmark in one run, one table of figures: ``python -m bench`` (from the repository root).

Each benchmark runs as its own subprocess (fresh interpreter, BLAS/OpenMP threads pinned to 1 as each
script asks), in the order below; its output is kept (``--logs DIR``) and its figure lines (see
``bench/_figures.py``) are gathered into one table with the machine's description and the load average
beside every figure.  The default sizes are the quick ones (the whole suite in roughly 10-20 minutes on 2
cores); ``--full`` runs the sizes README quotes (about an hour and a half, most of it the profile solves,
the soak and the hour-long memory run).

    python -m bench [--full] [--only NAME ...] [--skip NAME ...] [--json FILE] [--logs DIR] [--force] [--list]

Exit status: 0 when every benchmark ran (a target not met is a figure, not a failure), 1 when one failed
(its row says so; the rest still run), 2 for bad arguments, 130 on Ctrl-C (the table so far is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _figures import parse  # noqa: E402

#: (name, quick arguments, full arguments): the scripts bench/NAME.py in the order they run.
BENCHES: tuple[tuple[str, list[str], list[str]], ...] = (
    ("closed_loop", ["--repeat", "1"], []),
    ("estimator_stage", ["--seconds", "3"], []),
    ("fusion", [], []),
    ("kalman", [], []),
    ("window", [], []),
    ("profiles", ["--n", "8", "--cold", "3"], []),
    ("profiles_fatrop", ["--repeat", "1"], []),
    ("profiles_derivatives", ["--reps", "1"], ["--reps", "4"]),
    ("profiles_ipopt", ["--mt", "4", "--mj", "3"], []),
    ("campaign", ["--runs", "4", "--rounds", "1"], ["--runs", "8", "--rounds", "2"]),
    ("table_link", ["--n", "2000", "--speeds", "1", "2", "4", "--seconds", "2"], []),
    ("table_soak", ["--table-s", "20", "--speed", "4"], ["--table-s", "600", "--speed", "4"]),
    ("memory", ["--short", "10", "--hour", "120", "--repeat", "1"], []),
    ("loop_vs_commit", ["--rounds", "3"], []),
    ("calibration_labels", ["1"], []),
    ("integrators", [], []),
)
NAMES = tuple(b[0] for b in BENCHES)


def machine() -> str:
    """One line: CPU model, cores, memory, OS, Python and the numeric libraries' versions."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kib = int(next(x for x in Path("/proc/meminfo").read_text().splitlines()
                       if x.startswith("MemTotal")).split()[1])
        mem = f", {kib / 2**20:.0f} GiB"
    except (OSError, StopIteration, ValueError):
        pass
    versions = []
    for mod in ("numpy", "scipy", "casadi", "fmpy"):
        try:
            versions.append(f"{mod} {__import__(mod).__version__}")
        except ImportError:
            versions.append(f"{mod} missing")
    return (f"{cpu}, {os.cpu_count()} cores{mem}, {platform.system()} {platform.release()}, Python "
            f"{platform.python_version()}, {', '.join(versions)}")


def _cell(x) -> str:
    return "" if x is None else str(x)


def table(rows: list[dict]) -> str:
    """The figures as a Markdown table (what README quotes)."""
    out = ["| benchmark | figure | value | target | met | load |", "|---|---|---|---|---|---|"]
    for r in rows:
        met = {True: "yes", False: "**no**", None: ""}[r.get("met")]
        val = f"{r['value']} {r.get('unit', '')}".strip()
        if r.get("note"):
            val += f" ({r['note']})"
        out.append(f"| {r['bench']} | {r['name']} | {val} | {_cell(r.get('target'))} | {met} | "
                   f"{_cell(r.get('load'))} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="the sizes README quotes (long)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these benchmarks")
    ap.add_argument("--skip", nargs="+", metavar="NAME", default=[], help="leave these out")
    ap.add_argument("--json", type=Path, help="also write the figures and the machine to this JSON file")
    ap.add_argument("--logs", type=Path, help="keep each benchmark's full output in DIR/NAME.log")
    ap.add_argument("--force", action="store_true", help="overwrite an existing --json file or --logs files")
    ap.add_argument("--list", action="store_true", help="list the benchmarks and their arguments, run nothing")
    args = ap.parse_args(argv)
    for n in (args.only or []) + args.skip:
        if n not in NAMES:
            ap.error(f"no benchmark named {n!r} (there are: {', '.join(NAMES)})")
    chosen = [b for b in BENCHES if (not args.only or b[0] in args.only) and b[0] not in args.skip]
    if args.list:
        for name, quick, full in BENCHES:
            print(f"{name:20s} quick: {' '.join(quick) or '(defaults)'}   full: {' '.join(full) or '(defaults)'}")
        return 0
    # outputs checked before anything runs
    if args.json is not None and args.json.exists() and not args.force:
        ap.error(f"{args.json} exists (use --force to overwrite it)")
    if args.logs is not None:
        clash = [args.logs / f"{b[0]}.log" for b in chosen if (args.logs / f"{b[0]}.log").exists()]
        if clash and not args.force:
            ap.error(f"{clash[0]} exists (use --force to overwrite the logs)")
        args.logs.mkdir(parents=True, exist_ok=True)

    desc = machine()
    print(f"machine: {desc}", flush=True)
    print(f"load average at start: {', '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    rows: list[dict] = []
    failed: list[str] = []
    t_all = time.perf_counter()
    interrupted = False
    for i, (name, quick, full) in enumerate(chosen, 1):
        cmd = [sys.executable, str(HERE / f"{name}.py"), *(full if args.full else quick)]
        print(f"[{i}/{len(chosen)}] {name}: {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        try:
            p = subprocess.run(cmd, cwd=HERE.parent, env=env, capture_output=True, text=True)
        except KeyboardInterrupt:
            interrupted = True
            print(f"interrupted during {name}", file=sys.stderr)
            break
        wall = time.perf_counter() - t0
        if args.logs is not None:
            (args.logs / f"{name}.log").write_text(p.stdout + ("\n--- stderr ---\n" + p.stderr if p.stderr else ""))
        figs = parse(p.stdout)
        for f in figs:
            rows.append({"bench": name, **f})
        if p.returncode != 0:
            failed.append(name)
            tail = (p.stderr.strip().splitlines() or ["(no stderr)"])[-1]
            rows.append({"bench": name, "name": "FAILED", "value": f"exit {p.returncode}", "note": tail[:160],
                         "met": False})
        elif not figs:
            rows.append({"bench": name, "name": "(no figure lines)", "value": "see its output", "met": None})
        print(f"    {wall:.0f} s, {len(figs)} figures{', FAILED' if p.returncode else ''}", file=sys.stderr,
              flush=True)
    total = time.perf_counter() - t_all
    print()
    print(table(rows))
    print(f"\n{len(chosen)} benchmarks ({'full' if args.full else 'quick'} sizes) in {total / 60:.1f} min; load "
          f"average at the end: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.json is not None:
        args.json.write_text(json.dumps({"machine": desc, "full": args.full, "seconds": round(total, 1),
                                         "figures": rows}, indent=1) + "\n")
        print(f"figures written to {args.json}")
    if interrupted:
        print("interrupted: the table above holds the benchmarks that finished", file=sys.stderr)
        return 130
    if failed:
        print(f"failed: {', '.join(failed)} (see {'the logs' if args.logs else 'their output with --logs DIR'})",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
