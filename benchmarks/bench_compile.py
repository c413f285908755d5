"""numba's compile time on a fresh clone: what every new process pays before its first step.

A fresh clone has no numba cache, so the first run of anything (the README's ``python train.py``,
each of its worker processes, the test suite) compiles every kernel it reaches. This runs, in a
child process with an empty cache directory, three steps of each teacher of the default job's
mixture on its part's scenario (the kernels DAgger's first round compiles), and reports the
compile time numba's events record: in all, and per function with how many compilations (a
function compiled for several argument types is compiled, and paid for, once per type).

    python benchmarks/bench_compile.py            # about 2 minutes on 2 cores
    python benchmarks/bench_compile.py --top 10 --parts 1
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = """
import collections, json, sys, time
from numba.core import event
n_parts = int(sys.argv[1])
start = time.perf_counter()
with event.install_recorder("numba:compile") as rec:
    from agents.learning.jobs import EvaluationJob, run_job
    from agents.learning.training import TrainConfig
    for p in TrainConfig().validate()[:n_parts]:
        run_job(EvaluationJob(p.teacher, p.scenario, (1,), "t", p.label, step_limit=3))
wall = time.perf_counter() - start
own = collections.Counter()  # seconds spent in each function's compilation, not its callees'
count = collections.Counter()
stack, last = [], None
for ts, ev in rec.buffer:
    f = ev.data["dispatcher"].py_func
    name = f"{f.__module__}.{f.__qualname__}"
    if stack:
        own[stack[-1]] += ts - last
    last = ts
    if ev.is_start:
        stack.append(name)
        count[name] += 1
    else:
        stack.pop()
print(json.dumps({"wall": wall, "own": own, "count": count}))
"""


def measure(parts: int) -> dict:
    """The child's record, compiled from an empty numba cache (removed afterwards)."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        run = subprocess.run([sys.executable, "-c", CHILD, str(parts)], cwd=root, env=env,
                             capture_output=True, text=True)  # fmt: skip
    if run.returncode != 0:
        raise SystemExit(f"the compile run failed:\n{run.stderr[-2000:]}")
    return json.loads(run.stdout.splitlines()[-1])


def report(rec: dict, top: int) -> str:
    own, count = rec["own"], rec["count"]
    lines = [
        f"wall {rec['wall']:.1f} s; compile {sum(own.values()):.1f} s in "
        f"{sum(count.values())} compilations of {len(count)} functions",
        "",
        "| function | compilations | seconds (own) |",
        "|---|---:|---:|",
    ]
    for name in sorted(own, key=own.get, reverse=True)[:top]:
        lines.append(f"| {name} | {count[name]} | {own[name]:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> str:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--parts", type=int, default=100,
                   help="the first N parts of the default mixture (default: all)")  # fmt: skip
    p.add_argument("--top", type=int, default=15, help="functions listed (default 15)")
    args = p.parse_args(argv)
    if args.parts < 1 or args.top < 0:
        p.error(f"--parts must be >= 1 and --top >= 0, got {args.parts} and {args.top}")
    start = time.perf_counter()
    text = report(measure(args.parts), args.top)
    print(text)
    print(f"\n({time.perf_counter() - start:.0f} s in all)")
    return text


if __name__ == "__main__":
    main()
