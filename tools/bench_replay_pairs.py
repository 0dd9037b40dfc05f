"""``cevkf replay --asap`` of two checkouts in alternating pairs: which is faster, by how much.

    python tools/bench_replay_pairs.py --base DIR [--other DIR] [--runs ekf:1,ekf:32,ukf:64]
                                       [--pairs 6] [--repeat 3] [--shot DIR] [--duration S]

On a machine whose speed drifts (a shared host), two versions timed one
after the other differ by the drift. Here each pair runs both checkouts in
turn, in fresh processes with each checkout's own ``src`` first on the path,
the order alternating from pair to pair; every process replays the shot as
fast as possible ``--repeat`` times per run after one untimed replay (the
numba cache of each checkout is its own), and reports the median multiple of
real time. The table gives both checkouts' medians over the pairs and their
range, and the median of the paired ratios (other / base): the figure that
the drift cancels from.

The shot is simulated once (the default shot of ``cevkf simulate``, 0.5 s)
unless ``--shot`` names one; both checkouts replay the same files.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

_CHILD = """
import json, statistics, sys, warnings
sys.path.insert(0, sys.argv[1] + "/tools")
from bench_replay import _asap
from cevkf.estimators.batch import EstimationWarning
from cevkf.shot.io import read_shot
warnings.simplefilter("ignore", EstimationWarning)
shot = read_shot(sys.argv[2])
out = {}
for spec in sys.argv[3].split(","):
    method, step = spec.split(":")
    _asap(shot, method, int(step))
    reps = range(int(sys.argv[4]))
    runs = [_asap(shot, method, int(step))[0]["real_time_multiple"] for _ in reps]
    out[spec] = statistics.median(runs)
print(json.dumps(out))
"""


def _one(tree: Path, shot: Path, runs: str, repeat: int) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(tree), str(shot), runs, str(repeat)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: the replay failed:\n{proc.stderr}")
    result: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", type=Path, required=True, help="checkout to compare against")
    ap.add_argument("--other", type=Path, default=Path(__file__).resolve().parents[1],
                    help="checkout compared (default: this one)")  # fmt: skip
    ap.add_argument("--runs", default="ekf:1,ekf:16,ekf:32,ekf:64,ukf:1,ukf:32,ukf:64",
                    help="filter:frame-step pairs")  # fmt: skip
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=3, help="replays per process and run")
    ap.add_argument("--shot", type=Path, help="shot directory (default: simulate one)")
    ap.add_argument("--duration", type=float, default=None, help="simulated record length (s)")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="cevkf-pairs-") as tmp:
        shot = args.shot
        if shot is None:
            from _shots import simulate

            shot = simulate(Path(tmp), args.duration)
        trees = {"base": args.base.resolve(), "other": args.other.resolve()}
        got: dict[str, list[dict[str, float]]] = {k: [] for k in trees}
        for i in range(args.pairs):
            order = list(trees) if i % 2 == 0 else list(reversed(trees))
            for name in order:
                got[name].append(_one(trees[name], shot, args.runs, args.repeat))
    print(f"base {trees['base']}, other {trees['other']}: {args.pairs} alternating pairs, "
          f"medians of {args.repeat} replays a process (x real time)")  # fmt: skip
    print(f"{'run':<10}{'base':>8}{'range':>14}{'other':>8}{'range':>14}{'other/base':>12}")
    for spec in args.runs.split(","):
        b = [d[spec] for d in got["base"]]
        o = [d[spec] for d in got["other"]]
        ratio = statistics.median(y / x for x, y in zip(b, o, strict=True))
        print(
            f"{spec:<10}{statistics.median(b):>8.2f}{f'{min(b):.2f}-{max(b):.2f}':>14}"
            f"{statistics.median(o):>8.2f}{f'{min(o):.2f}-{max(o):.2f}':>14}{ratio:>12.3f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
