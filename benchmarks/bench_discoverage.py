"""Time of one DisCoverage decision (every robot's heading) for the whole team: fast vs exact.

One episode (default thesis-multi5, 5 robots) is played with the fast evaluation; at every step the
same snapshot is also decided by a second policy with ``evaluation="exact"`` (order alternating
between steps), the two action sets are checked to be identical, and both times are recorded.
On a sample of steps the plain numpy reference (``exact_log_scores``, scipy logsumexp) is timed
too. Prints a markdown table; ``--out`` also writes it.

``--geodesic`` times the obstacle-aware variant instead (``geodesic=True``, docs/controllers.md
§4a) on a map (default office-5), with ``speed_control`` as in ``experiments.maps``: the whole
decision (fast and exact, again the same actions) and the distance field alone.

    python benchmarks/bench_discoverage.py            # thesis-multi5, seed 0
    python benchmarks/bench_discoverage.py --scenario swarm-20 --steps 200
    python benchmarks/bench_discoverage.py --geodesic  # office-5, seed 0
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _row(label, t, n, note=""):
    t = np.asarray(t) * 1e3
    return (
        f"| {label} | {np.median(t):.3f} | {t.mean():.3f} | {np.percentile(t, 90):.3f} "
        f"| {1e3 * t.mean() / n:.0f} | {note} |"
    )


def _timed_pair(fast, exact, t_fast, t_exact, obs, world, step: int) -> dict:
    """Both evaluations' decisions on one step, timed in alternating order (neither always
    warms the caches for the other); they must agree action for action."""
    pair = [(fast, t_fast), (exact, t_exact)]
    if step % 2:
        pair.reverse()
    acts = {}
    for pol, times in pair:
        t0 = time.perf_counter()
        acts[pol.evaluation] = pol.act(obs, world)
        times.append(time.perf_counter() - t0)
    for agent in acts["fast"]:
        if not np.array_equal(acts["fast"][agent], acts["exact"][agent]):
            raise AssertionError(
                f"step {step} {agent}: fast {acts['fast'][agent]} != exact {acts['exact'][agent]}"
            )
    return acts


def run_geodesic(scenario: str, seed: int, steps: int) -> str:
    """The geodesic variant's decision time over one episode (fast, checked against exact)."""
    import mrcov_env
    from baselines import make_policy
    from baselines._common import frontier_cells

    env = mrcov_env.parallel_env(scenario, max_steps=max(steps, 1), speed_control=True)
    obs, _ = env.reset(seed=seed)
    fast = make_policy("discoverage", evaluation="fast", geodesic=True)
    exact = make_policy("discoverage", evaluation="exact", geodesic=True)
    for p in (fast, exact):
        p.reset(env, seed)
        p.act(obs, env.world)  # numba compilation / cache load is not a decision
        p.reset(env, seed)
    world = env.world
    n = world.n_robots
    t_fast, t_exact, t_field, n_cells = [], [], [], []
    step = 0
    while env.agents and step < steps:
        acts = _timed_pair(fast, exact, t_fast, t_exact, obs, world, step)
        cells, _ = frontier_cells(world)
        n_cells.append(len(cells))
        t0 = time.perf_counter()
        fast.field.compute(world.positions, targets=cells)
        t_field.append(time.perf_counter() - t0)
        obs, *_ = env.step(acts["fast"])
        step += 1
    free = int(world.free.sum())
    ratio = np.mean(t_exact) / np.mean(t_fast)
    return "\n".join([
        f"Geodesic DisCoverage decision for {n} robots, {scenario} ({free} free cells), seed "
        f"{seed}, speed_control: {step} steps, {np.mean(n_cells):.0f} frontier cells on average; "
        "fast and exact chose the same action at every step.",
        "",
        "| evaluation | median ms | mean ms | p90 ms | mean us / robot | note |",
        "|---|---|---|---|---|---|",
        _row("geodesic fast: whole decision (act)", t_fast, n),
        _row("geodesic exact: whole decision (act)", t_exact, n, f"{ratio:.1f}x the fast time"),
        _row("  distance field alone (up to the last frontier cell)", t_field, n),
    ])  # fmt: skip


def run(scenario: str, seed: int, steps: int, numpy_every: int) -> str:
    import mrcov_env
    from baselines import make_policy
    from baselines._common import frontier_cells
    from baselines.discoverage import candidate_headings
    from baselines.discoverage_reference import exact_log_scores

    env = mrcov_env.parallel_env(scenario, max_steps=max(steps, 1))
    obs, _ = env.reset(seed=seed)
    fast = make_policy("discoverage", evaluation="fast")
    exact = make_policy("discoverage", evaluation="exact")
    for p in (fast, exact):
        p.reset(env, seed)
        p.act(obs, env.world)  # numba compilation / cache load is not a decision
    for p in (fast, exact):
        p.reset(env, seed)
    world = env.world
    n = world.n_robots
    thetas = candidate_headings(72)
    t_fast, t_exact, t_numpy, t_snap, n_exact, n_cells = [], [], [], [], [], []
    k_fast, k_exact = [], []  # the decision kernel alone, on the same snapshot
    step = 0
    while env.agents and step < steps:
        acts = _timed_pair(fast, exact, t_fast, t_exact, obs, world, step)
        n_exact.append(fast.last_exact.sum())
        t0 = time.perf_counter()  # the snapshot part of a decision
        snap = fast.snapshot(world)
        t_snap.append(time.perf_counter() - t0)
        for flag, times in ((True, k_fast), (False, k_exact))[:: 1 if step % 2 else -1]:
            t0 = time.perf_counter()
            fast.run_kernel(snap, flag)
            times.append(time.perf_counter() - t0)
        cells, _ = frontier_cells(world)
        labels = snap["labels"]
        n_cells.append(len(cells))
        if numpy_every and step % numpy_every == 0 and len(cells):
            logphi = np.log(world.gain_static[cells[:, 0], cells[:, 1]])
            P = world.positions
            t0 = time.perf_counter()
            for i in range(n):
                own = labels == i
                if own.any():
                    exact_log_scores(P[i], cells[own], logphi[own], thetas)
            t_numpy.append(time.perf_counter() - t0)
        obs, *_ = env.step(acts["fast"])
        step += 1

    def row(label, t, note=""):
        return _row(label, t, n, note)

    ratio = np.mean(t_exact) / np.mean(t_fast)
    kratio = np.mean(k_exact) / np.mean(k_fast)
    lines = [
        f"DisCoverage decision for {n} robots, {scenario}, seed {seed}: {step} steps, "
        f"{np.mean(n_cells):.0f} frontier cells on average; fast and exact chose the same "
        f"action at every step.",
        "",
        "| evaluation | median ms | mean ms | p90 ms | mean us / robot | note |",
        "|---|---|---|---|---|---|",
        row(
            "fast: whole decision (act)",
            t_fast,
            f"{np.sum(n_exact) / (n * step):.2f} exact candidates / robot-step",
        ),
        row(
            "exact: whole decision (act), all 72 candidates", t_exact, f"{ratio:.1f}x the fast time"
        ),
        row("  kernel only, fast", k_fast, ""),
        row("  kernel only, exact", k_exact, f"{kratio:.1f}x the fast kernel"),
    ]
    if t_numpy:
        lines.append(
            row("numpy reference (logsumexp), kernel only", t_numpy, f"every {numpy_every}th step")
        )
    lines.append(
        row(
            "  snapshot: frontier cells, labels, log Phi, candidate masks",
            t_snap,
            "shared by fast and exact",
        )
    )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", help="default: thesis-multi5 (--geodesic: office-5)")
    ap.add_argument(
        "--geodesic",
        action="store_true",
        help="time the geodesic variant (docs/controllers.md §4a)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=1000, help="at most this many steps")
    ap.add_argument(
        "--numpy-every",
        type=int,
        default=10,
        help="time the numpy reference every k-th step (0: never)",
    )
    ap.add_argument("--out", help="also write the table to this file")
    args = ap.parse_args()
    if args.geodesic:
        table = run_geodesic(args.scenario or "office-5", args.seed, args.steps)
    else:
        table = run(args.scenario or "thesis-multi5", args.seed, args.steps, args.numpy_every)
    print(table)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(table + "\n")


if __name__ == "__main__":
    main()
