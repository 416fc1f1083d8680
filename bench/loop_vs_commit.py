"""The closed loop (rk4-c) of this checkout against another commit's, as interleaved subprocesses.

Each round runs one subprocess per tree, alternating which goes first; each
subprocess times the same 10 s PI loop at 1 kHz on the true rate (ideal
sensors), best of ``--repeat`` in-process, on the same FMU file.  Each tree
runs its default path: in this one the built-in PI runs compiled with the
plant (docs/closed_loop.md "Compiled built-in laws"); c9f749a ran it in
Python per period.  The figure
is the per-round ratio of loop speeds (this tree / other), whose median and
range are printed: on a shared machine a ratio of neighbours in time is far
steadier than either speed.  Run::

    python bench/loop_vs_commit.py [--commit c9f749a] [--rounds 7]

The other commit is checked out with ``git worktree add --detach`` into a
temporary folder (removed at the end).  Both the API of the table source
(this tree) and the older ``LoopRunner(plant, ...)`` one are driven.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _figures import figure  # noqa: E402  (bench/ is sys.path[0])

ROOT = Path(__file__).resolve().parents[1]

SNIPPET = r'''
import json, sys, time
from ratetable.loop import LoopRunner, PIRateController, Segment, SegmentSchedule
from ratetable.plant import Plant
from ratetable.units import DEG
fmu, repeat = sys.argv[1], int(sys.argv[2])
try:
    from ratetable.source.fmu_table import FmuTable
except ImportError:
    FmuTable = None
DT = 1e-3
best = float("inf")
for _ in range(repeat + 1):  # the first is a warm-up
    ref = SegmentSchedule([Segment("ramp", 1.0, 1.0 * DEG), Segment("hold", 10.0, 1.0 * DEG)])
    ctrl = PIRateController(ref, DT, kp=80.0, ki=1600.0, v_limit=45.0, t_track=0.05, feedback="w")
    with Plant(fmu, solver="rk4", backend="c") as p:
        runner = LoopRunner(FmuTable(p) if FmuTable else p, ctrl, rate=1000.0)
        rec = runner.run(10.0)
    best = min(best, rec.meta["wall_s"]) if _ else best
print(json.dumps({"steps_per_s": 10000 / best, "w_end": float(rec["w"][-1])}))
'''


def _run(tree: Path, fmu: Path, repeat: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree / "python"))
    res = subprocess.run([sys.executable, "-c", SNIPPET, str(fmu), str(repeat)], env=env, capture_output=True,
                         text=True, timeout=600)
    if res.returncode:
        raise SystemExit(f"{tree}: benchmark subprocess failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--commit", default="c9f749a", help="the other commit (default: c9f749a, before the table source)")
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds")
    ap.add_argument("--repeat", type=int, default=3, help="best of N loop runs inside each subprocess")
    args = ap.parse_args(argv)

    sys.path.insert(0, str(ROOT / "python"))
    from ratetable.compiler.build import ensure_fmu

    fmu = ensure_fmu()
    tmp = Path(tempfile.mkdtemp(prefix="rt_bench_commit_"))
    other = tmp / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(other), args.commit], check=True)
    try:
        ratios, ours, theirs = [], [], []
        for r in range(args.rounds):
            pair = [("this", ROOT), ("other", other)]
            if r % 2:
                pair.reverse()
            got = {name: _run(tree, fmu, args.repeat) for name, tree in pair}
            if got["this"]["w_end"] != got["other"]["w_end"]:
                print(f"note: final rates differ: {got['this']['w_end']!r} vs {got['other']['w_end']!r}")
            ours.append(got["this"]["steps_per_s"])
            theirs.append(got["other"]["steps_per_s"])
            ratios.append(ours[-1] / theirs[-1])
            print(f"round {r + 1}: this {ours[-1]:9,.0f} steps/s   {args.commit} {theirs[-1]:9,.0f} steps/s   "
                  f"ratio {ratios[-1]:.3f}")
        print(f"\nrk4-c loop, 10 s at 1 kHz, PI on w: this / {args.commit} = median {statistics.median(ratios):.3f} "
              f"(range {min(ratios):.3f}-{max(ratios):.3f}, {args.rounds} interleaved rounds); "
              f"this {statistics.median(ours):,.0f} steps/s, {args.commit} {statistics.median(theirs):,.0f} steps/s")
        med = statistics.median(ratios)
        figure(f"rk4-c loop this / {args.commit} (interleaved subprocesses, median)", round(med, 3), "x",
               target=">= 3 (issue 20, vs c9f749a)", met=med >= 3 if args.commit == "c9f749a" else None,
               note=f"range {min(ratios):.3f}-{max(ratios):.3f}; this tree runs the compiled law path (its default)")
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(other)], check=False)
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
