"""B1 DisCoverage (Haumann et al. 2010), with the B3 collision and B4 obstacle options
(``docs/controllers.md`` sections 0, 1, 3 and 4).

For robot i and every candidate heading ``theta_k = -pi + 2 pi k / K``::

    H_i(theta) = sum_{q in F_i} exp(-wrap(beta_q - theta)^2 / (2 sigma_theta^2)) * w_q,
    w_q        = exp(-|q - p_i|^2 / (2 rho^2)) * Phi(q)

over the frontier cells ``F_i`` of robot i's own Voronoi cell; the robot turns to the best
candidate and moves one step. Selection order: candidates whose forward point leaves the map are
dropped; then (if enabled) the smallest obstacle violation, then the smallest collision violation
(lexicographic, the "c sufficiently large" limit); then the largest ``H``. ``H`` values within a
relative ``tie_tol`` of the best are ties, settled by the candidate closest to the current heading,
then the lowest ``k``. With no candidate left the robot heads for the map centre.

**Log domain.** ``log w_q = -d^2 / (2 rho^2) + log Phi(q)`` spans hundreds of units over a map
(``exp(-d^2/200)`` underflows beyond 376 m), so every ``H`` is computed relative to
``m = max_q log w_q``: ``H_k = e^m sum_q exp(log w_q - m - delta_qk^2 / (2 sigma^2))``. The sum is at
least ``exp(-pi^2 / (2 sigma^2))`` (the heaviest cell's angular factor), so it never underflows,
and comparing the scaled sums is comparing ``log H`` (a logsumexp with the shift taken out).

**Fast evaluation** (``evaluation="fast"``, the default). The weights ``w_q`` are histogrammed by
bearing into ``n_bins`` bins, keeping per bin the zeroth, first and second moments of the offset
``e_q = beta_q - beta_b`` from the bin centre. A Taylor expansion of the angular kernel around each
bin centre then gives, through four precomputed ``(n_bins, K)`` kernels, an estimate ``A_k`` of
``H_k`` and a rigorous bound ``E_k`` on its error (Lagrange remainder ``max |g''| e^2 / 2``; bins
that straddle the wrap at +-pi use a zeroth-order bound). Only the candidates whose upper bound
reaches the best lower bound are evaluated exactly, so the chosen heading is *the same* as that
of the exact evaluation (``evaluation="exact"``: all K candidates exactly). On thesis-multi5 about
0.7 candidates per robot-step need the exact sum, and the kernel takes ~12 us per robot, ~5x less
than the exact numba kernel (``benchmarks/bench_discoverage.py``). ``baselines.discoverage_reference``
holds the plain numpy reference of ``log H`` and one-robot entry points for tests.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

from baselines import geodesic as geo
from baselines._common import (
    ScriptedPolicy,
    check_bool,
    check_choice,
    check_positive,
    frontier_cells,
)
from mrcov_env.core.geometry import wrap_difference, wrap_differences

PI = math.pi
TWO_PI = 2.0 * math.pi
IDLE_MODES = ("stop", "lloyd", "global", "rendezvous")
GAINS = ("static", "total")
EVALUATIONS = ("fast", "exact")
_SLACK = 1e-9  # relative slack on the bounds for floating-point rounding (true errors ~1e-13)
DIST_TOL = 1e-6  # rad: heading distances closer than this are equal (float32 actions err ~1e-7)

NO_CELLS = -1  # decision codes: the robot had no frontier cells to evaluate
NO_CANDIDATE = -2  # frontier cells, but every candidate was dropped (map edge)
SKIPPED = -3


@njit(cache=True, nogil=True)
def add_mine_gain(logphi, cells, found, amplitude, inv2s2):
    """``log(Phi(q) + A sum_m exp(-|q - m|^2 inv2s2))`` for the frontier cells ``cells`` (their
    centres are ``cells + 0.5``) and found mines ``found`` (metres), from ``logphi = log Phi``:
    a fresh array, as a log-sum-exp (Phi and the sum both underflow far from their peaks)."""
    out = np.empty(logphi.shape[0])
    log_a = math.log(amplitude)
    for j in range(cells.shape[0]):
        qx = cells[j, 0] + 0.5
        qy = cells[j, 1] + 0.5
        s = 0.0
        for m in range(found.shape[0]):
            dx = qx - found[m, 0]
            dy = qy - found[m, 1]
            s += math.exp(-(dx * dx + dy * dy) * inv2s2)
        a = logphi[j]
        b = log_a + math.log(s) if s > 0.0 else -np.inf
        hi = max(a, b)
        out[j] = hi if hi == -np.inf else hi + math.log(math.exp(a - hi) + math.exp(b - hi))
    return out


def candidate_headings(n: int) -> np.ndarray:
    """``theta_k = -pi + 2 pi k / n``, k = 0 .. n-1 (docs/controllers.md §0)."""
    return -PI + TWO_PI * np.arange(n) / n


# ---------------------------------------------------------------------------- numba kernels
@njit(cache=True, nogil=True)
def _gather(px, py, qx, qy, logphi, labels, lab, inv2rho2, beta, lw):
    """Bearing and log weight of the cells labelled ``lab`` (all if lab < 0); returns (n, max)."""
    n = 0
    m = -np.inf
    for j in range(qx.shape[0]):
        if lab >= 0 and labels[j] != lab:
            continue
        lphi = logphi[j]
        if not lphi > -np.inf:  # Phi = 0 (or NaN): no contribution
            continue
        dx = qx[j] - px
        dy = qy[j] - py
        v = lphi - (dx * dx + dy * dy) * inv2rho2
        beta[n] = math.atan2(dy, dx)
        lw[n] = v
        if v > m:
            m = v
        n += 1
    return n, m


@njit(cache=True, nogil=True)
def _exact_score(beta, lw, n, m, theta, c):
    """``H(theta) / e^m`` evaluated cell by cell."""
    s = 0.0
    for j in range(n):
        d = wrap_difference(beta[j] - theta)
        s += math.exp(lw[j] - m - c * d * d)
    return s


@njit(cache=True, nogil=True)
def _select(scores, valid, thetas, cur, tol):
    """Best valid score; ties (within ``tol`` relative) to the heading closest to ``cur``, then
    the lowest index."""
    best = -np.inf
    for k in range(scores.shape[0]):
        if valid[k] and scores[k] > best:
            best = scores[k]
    if best == -np.inf:
        return NO_CANDIDATE
    thr = best * (1.0 - tol)
    dmin = np.inf
    for k in range(scores.shape[0]):
        if valid[k] and scores[k] >= thr:
            d = abs(wrap_difference(thetas[k] - cur))
            if d < dmin:
                dmin = d
    for k in range(scores.shape[0]):
        if (
            valid[k]
            and scores[k] >= thr
            and abs(wrap_difference(thetas[k] - cur)) <= dmin + DIST_TOL
        ):
            return k
    return NO_CANDIDATE  # unreachable


@njit(cache=True, nogil=True)
def _histogram_bounds(beta, lw, n, m, G0, G1, G2, Gerr, A, E):
    """Fill ``A[k]`` (estimate) and ``E[k]`` (error bound) with ``|H_k / e^m - A[k]| <= E[k]``:
    bearing histogram of the weights with first and second moments of the in-bin offsets, then
    the Taylor kernels of ``bin_kernels`` (bins with no weight are skipped)."""
    nk = A.shape[0]
    nbins = G0.shape[0]
    width = TWO_PI / nbins
    inv = 1.0 / width
    S = np.zeros(nbins)
    M1 = np.zeros(nbins)
    M2 = np.zeros(nbins)
    for j in range(n):
        b = int((beta[j] + PI) * inv)
        if b >= nbins:
            b = nbins - 1
        elif b < 0:
            b = 0
        e = beta[j] - (-PI + (b + 0.5) * width)
        w = math.exp(lw[j] - m)
        S[b] += w
        M1[b] += w * e
        M2[b] += w * e * e
    for k in range(nk):
        A[k] = 0.0
        E[k] = 0.0
    for b in range(nbins):
        s = S[b]
        if s == 0.0:
            continue
        m1 = M1[b]
        m2 = M2[b]
        for k in range(nk):
            A[k] += s * G0[b, k] + m1 * G1[b, k]
            E[k] += m2 * G2[b, k] + s * Gerr[b, k]
    for k in range(nk):
        E[k] += _SLACK * (abs(A[k]) + E[k])


@njit(cache=True, nogil=True)
def _decide_one(
    px, py, cur, beta, lw, n, m, allowed, thetas, c, fast, G0, G1, G2, Gerr, tol, scores, valid
):
    """Chosen candidate of one robot whose cells are ``beta[:n], lw[:n]``; also returns how many
    candidates were evaluated exactly."""
    nk = thetas.shape[0]
    any_allowed = False
    for k in range(nk):
        valid[k] = False
        scores[k] = -np.inf
        if allowed[k]:
            any_allowed = True
    if not any_allowed:
        return NO_CANDIDATE, 0
    if not fast:
        for k in range(nk):
            if allowed[k]:
                scores[k] = _exact_score(beta, lw, n, m, thetas[k], c)
                valid[k] = True
        return _select(scores, valid, thetas, cur, tol), nk

    A = np.zeros(nk)
    E = np.zeros(nk)
    _histogram_bounds(beta, lw, n, m, G0, G1, G2, Gerr, A, E)
    lo = -np.inf
    for k in range(nk):
        if allowed[k] and A[k] - E[k] > lo:
            lo = A[k] - E[k]
    thr = lo * (1.0 - tol)
    n_exact = 0
    for k in range(nk):
        if allowed[k] and A[k] + E[k] >= thr:
            scores[k] = _exact_score(beta, lw, n, m, thetas[k], c)
            valid[k] = True
            n_exact += 1
    return _select(scores, valid, thetas, cur, tol), n_exact


@njit(cache=True, nogil=True)
def decide_all(
    P,
    cur,
    qx,
    qy,
    logphi,
    labels,
    use_label,
    allowed,
    thetas,
    c,
    inv2rho2,
    fast,
    G0,
    G1,
    G2,
    Gerr,
    tol,
    out_k,
    out_exact,
):
    """DisCoverage decision of every robot i with ``use_label[i] != SKIPPED``: over the cells
    labelled ``use_label[i]`` (all cells if -1). ``out_k[i]``: the candidate index, NO_CELLS or
    NO_CANDIDATE; ``out_exact[i]``: candidates evaluated exactly."""
    nq = qx.shape[0]
    nk = thetas.shape[0]
    beta = np.empty(nq)
    lw = np.empty(nq)
    scores = np.empty(nk)
    valid = np.empty(nk, np.bool_)
    for i in range(P.shape[0]):
        out_exact[i] = 0
        lab = use_label[i]
        if lab == SKIPPED:
            out_k[i] = SKIPPED
            continue
        n, m = _gather(P[i, 0], P[i, 1], qx, qy, logphi, labels, lab, inv2rho2, beta, lw)
        if n == 0:
            out_k[i] = NO_CELLS
            continue
        k, ne = _decide_one(
            P[i, 0],
            P[i, 1],
            cur[i],
            beta,
            lw,
            n,
            m,
            allowed[i],
            thetas,
            c,
            fast,
            G0,
            G1,
            G2,
            Gerr,
            tol,
            scores,
            valid,
        )
        out_k[i] = k
        out_exact[i] = ne


# ---------------------------------------------------------------------------- Taylor kernels
@functools.lru_cache(maxsize=8)
def bin_kernels(n_headings: int, n_bins: int, sigma_theta: float):
    """The four ``(n_bins, K)`` kernels of the fast evaluation, for ``g(d) = exp(-c d^2)``:
    ``G0 = g(delta_bk)``, ``G1 = g'(delta_bk)``, ``G2 = max |g''| / 2`` over the bin (the Taylor
    remainder bound), and ``Gerr`` for bins that straddle the wrap at +-pi (there G0 is the mid
    value, G1 = G2 = 0 and Gerr bounds |g - G0|)."""
    c = 1.0 / (2.0 * sigma_theta**2)
    width = TWO_PI / n_bins
    h = 0.5 * width * (1.0 + 1e-6) + 1e-12  # half-width, generous for rounding
    centres = -PI + (np.arange(n_bins) + 0.5) * width
    thetas = candidate_headings(n_headings)
    delta = centres[:, None] - thetas[None, :]
    delta = wrap_differences(delta)

    def g(x):
        return np.exp(-c * x * x)

    def g2abs(x):
        return np.abs(4.0 * c * c * x * x - 2.0 * c) * g(x)

    lo, hi = delta - h, delta + h
    # max |g''| on [lo, hi]: at an end, or at a critical point of g'' (0, +-sqrt(3 / (2c)))
    g2max = np.maximum(g2abs(lo), g2abs(hi))
    for x in (0.0, math.sqrt(1.5 / c), -math.sqrt(1.5 / c)):
        g2max = np.where((lo <= x) & (x <= hi), np.maximum(g2max, g2abs(np.float64(x))), g2max)
    kink = np.abs(delta) + h >= PI
    gmin, gmax = g(PI), g(PI - 2.0 * h)
    G0 = np.where(kink, 0.5 * (gmin + gmax), g(delta))
    G1 = np.where(kink, 0.0, -2.0 * c * delta * g(delta))
    G2 = np.where(kink, 0.0, 0.5 * g2max * (1.0 + 1e-9))
    Gerr = np.where(kink, 0.5 * (gmax - gmin) * (1.0 + 1e-9), 0.0)
    out = tuple(np.ascontiguousarray(a) for a in (G0, G1, G2, Gerr))
    for a in out:
        a.flags.writeable = False
    return out


def segment_distance(points, a, b):
    """Distance from ``points`` (..., 2) to the segments [a, b] (broadcast, (..., 2))."""
    ab = b - a
    ap = points - a
    den = (ab * ab).sum(axis=-1)
    t = np.where(den > 0, (ap * ab).sum(axis=-1) / np.where(den > 0, den, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.sqrt(((points - closest) ** 2).sum(axis=-1))


def _lexicographic(mask: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Keep, per row, the allowed candidates of smallest cost (within 1e-9)."""
    c = np.where(mask, cost, np.inf)
    best = c.min(axis=1, keepdims=True)
    return mask & (c <= best + 1e-9)


# ---------------------------------------------------------------------------- the policy
class DisCoverage(ScriptedPolicy):
    """DisCoverage (docs/controllers.md B1), optionally with collision (B3) and obstacle (B4) avoidance.

    Parameters (keyword only):
        idle_mode: what a robot with no frontier in its Voronoi cell does. "stop" (thesis): it stays
            put (speed -1 under ``speed_control``; at constant speed it reverses every step, so it
            oscillates +-speed about its place); "lloyd": a step of ``speed`` towards the centroid
            of its free Voronoi cell, stopping within ``speed`` of it; "global": DisCoverage over
            all frontier cells; "rendezvous": under limited communication, towards the last known
            position of the teammate seen most recently (not yet in contact), staying once there
            and then dropping that sighting; with no such teammate (always, on the shared map),
            as "global".
        collision_avoidance: B3 forward simulation, ``viol = sum_j max(0, R_c - |p_i* - p_j*|)``
            with ``p_j* = p_j + v u(theta_j)`` from the snapshot (a robot that stayed put last step:
            ``p_j* = p_j``).
        collision_radius: R_c; None = ``scenario.collision_distance``.
        obstacle_avoidance: B4, ``sum_j max(0, R_j + margin - dist(o_j, segment))``; None = on iff
            the scenario has obstacles.
        obstacle_margin: r_margin (1 m).
        n_headings, sigma_theta, rho: K (72), sigma_theta (0.5 rad), rho (10 m).
        gain: "static" (Phi_static, B1) or "total" (``world.gain`` = Phi_static + Phi_dynamic, B2).
        evaluation: "fast" (histogram bounds + exact refinement; same choice) or "exact".
        n_bins: bearing bins of the fast evaluation (720).
        tie_tol: relative difference of ``H`` below which two candidates tie (1e-9).
        mine_gain, mine_gain_radius: A (0, off) and s (10 m) of an extra term of Phi around every
            found mine, ``Phi(q) + A sum_m exp(-|q - m|^2 / 2 s^2)``: a narrow, strong pull to the
            frontier beside the finds, which finds clustered mines sooner than VIG's gated, unit
            Gaussians (BENCHMARKS.md §5.2; ``docs/controllers.md`` §2a).
        geodesic: obstacle-aware variant (docs/controllers.md §4a): the Voronoi cell, the distance
            term and the bearings are geodesic (``baselines.geodesic``), and the robot follows the
            path to the frontier cell that weighs most at the best heading; ``collision_avoidance``
            then applies B3 to that motion, keeping each candidate step in free space
            (``geodesic.avoid_collisions``, docs/controllers.md §4b); ``obstacle_avoidance`` is
            moot (the paths avoid obstacles).
    """

    name = "discoverage"
    default_gain = "static"

    def __init__(
        self,
        *,
        idle_mode: str = "stop",
        collision_avoidance: bool = False,
        collision_radius: float | None = None,
        obstacle_avoidance: bool | None = None,
        obstacle_margin: float = 1.0,
        n_headings: int = 72,
        sigma_theta: float = 0.5,
        rho: float = 10.0,
        gain: str | None = None,
        evaluation: str = "fast",
        n_bins: int = 720,
        tie_tol: float = 1e-9,
        mine_gain: float = 0.0,
        mine_gain_radius: float = 10.0,
        geodesic: bool = False,
    ):
        gain = self.default_gain if gain is None else gain
        check_choice("idle_mode", idle_mode, IDLE_MODES)
        check_choice("gain", gain, GAINS)
        check_choice("evaluation", evaluation, EVALUATIONS)
        check_bool("collision_avoidance", collision_avoidance)
        check_bool("obstacle_avoidance", obstacle_avoidance, allow_none=True)
        check_bool("geodesic", geodesic)
        if geodesic and idle_mode == "rendezvous":
            raise ValueError(
                "idle_mode = 'rendezvous' with geodesic = True is not supported: the geodesic "
                "variant's idle robots use 'stop', 'lloyd' or 'global'"
            )
        if collision_radius is not None:
            check_positive("collision_radius", collision_radius)
        check_positive("n_headings", n_headings, integer=True)
        check_positive("n_bins", n_bins, integer=True)
        check_positive("sigma_theta", sigma_theta)
        check_positive("rho", rho)
        check_positive("tie_tol", tie_tol)
        check_positive("mine_gain_radius", mine_gain_radius)
        if isinstance(mine_gain, (bool, np.bool_)) or mine_gain != 0:  # 0: off
            check_positive("mine_gain", mine_gain)
        if not isinstance(obstacle_margin, (int, float)) or not obstacle_margin >= 0:
            raise ValueError(
                f"obstacle_margin = {obstacle_margin!r} is invalid: expected a number >= 0"
            )
        if n_bins < 8:
            raise ValueError(f"n_bins = {n_bins!r} is invalid: expected an integer >= 8")
        self.idle_mode = idle_mode
        self.collision_avoidance = bool(collision_avoidance)
        self.collision_radius = collision_radius
        self.obstacle_avoidance = obstacle_avoidance
        self.obstacle_margin = float(obstacle_margin)
        self.n_headings = int(n_headings)
        self.sigma_theta = float(sigma_theta)
        self.rho = float(rho)
        self.gain = gain
        self.evaluation = evaluation
        self.n_bins = int(n_bins)
        self.tie_tol = float(tie_tol)
        self.mine_gain = float(mine_gain)
        self.mine_gain_radius = float(mine_gain_radius)
        self.geodesic = bool(geodesic)
        self.thetas = candidate_headings(self.n_headings)
        self.kernels = bin_kernels(self.n_headings, self.n_bins, self.sigma_theta)
        self.last_exact = np.zeros(0, np.int64)  # candidates evaluated exactly, per robot

    # ------------------------------------------------------------------ Policy
    def reset(self, env, seed):
        super().reset(env, seed)
        s = self.scenario
        n = s.n_robots
        self.stopped = np.zeros(n, bool)
        self.rc = float(
            s.collision_distance if self.collision_radius is None else self.collision_radius
        )
        self.obstacles = np.asarray(s.obstacles, np.float64).reshape(-1, 3)
        self.use_obstacles = (
            len(self.obstacles) > 0
            if self.obstacle_avoidance is None
            else bool(self.obstacle_avoidance) and len(self.obstacles) > 0
        )
        self.step_vec = s.speed * np.column_stack([np.cos(self.thetas), np.sin(self.thetas)])
        base = getattr(env, "unwrapped", env)
        if self.gain == "static":
            with np.errstate(divide="ignore"):
                self.log_static = np.log(base.world.gain_static).ravel()
        self.out_k = np.zeros(n, np.int64)
        self.last_exact = np.zeros(n, np.int64)
        self.visited = np.full((n, n), -1, np.int64)  # rendezvous: sightings reached (their step)
        self.centre = np.array([s.width / 2.0, s.height / 2.0])
        if self.geodesic:  # the map may change between episodes: read it at every reset
            free = base.world.free
            if not geo.same_map(getattr(self, "field", None), free, s.obstacles):
                self.field = geo.GeodesicField(free, s.obstacles)

    per_robot_state = ("stopped", "out_k", "last_exact", "visited")

    def act(self, observations, world):
        """Every live robot's action; each robot's own view under limited communication."""
        return self.act_each(observations, world, self._act)

    def _act(self, observations, world):
        if self.geodesic:
            return self._geodesic_actions(observations, world)
        snap = self.snapshot(world)
        self.run_kernel(snap, self.evaluation == "fast")
        return self._actions(observations, world, snap["P"], snap["th"], snap["n_cells"])

    # ------------------------------------------------------------------ pieces
    def snapshot(self, world) -> dict:
        """Everything the decision kernel reads, from one ``WorldView`` snapshot: poses, own
        frontier cells with log Phi, Voronoi labels, which cells each robot uses (its own, all
        with ``idle_mode="global"``, or none) and the allowed candidates."""
        n = self.scenario.n_robots
        P = world.positions
        th = world.headings
        cells, logphi = self._frontier_logphi(world)
        labels = world.voronoi_labels_of(cells) if len(cells) else np.zeros(0, np.int32)
        use = np.arange(n, dtype=np.int64)
        no_own = np.bincount(labels, minlength=n) == 0
        glob = self.idle_mode == "global" or (
            self.idle_mode == "rendezvous" and self._rendezvous_target(world) < 0
        )
        use[no_own] = -1 if glob else SKIPPED
        if not world.shared:  # robot i's own view: only its decision counts
            use[np.arange(n) != world.index] = SKIPPED
        return {
            "P": P,
            "th": th,
            "qx": cells[:, 0] + 0.5,
            "qy": cells[:, 1] + 0.5,
            "logphi": logphi,
            "labels": labels,
            "use": use,
            "allowed": self.allowed_candidates(P, th),
            "n_cells": len(cells),
        }

    def run_kernel(self, snap: dict, fast: bool) -> None:
        """The decision of every robot: fills ``out_k`` and ``last_exact``."""
        decide_all(
            snap["P"],
            snap["th"],
            snap["qx"],
            snap["qy"],
            snap["logphi"],
            snap["labels"],
            snap["use"],
            snap["allowed"],
            self.thetas,
            1.0 / (2.0 * self.sigma_theta**2),
            1.0 / (2.0 * self.rho**2),
            fast,
            *self.kernels,
            self.tie_tol,
            self.out_k,
            self.last_exact,
        )

    def allowed_candidates(self, P: np.ndarray, th: np.ndarray) -> np.ndarray:
        """(N, K) bool: candidates kept after the map edge and the lexicographic violation
        filters (obstacles, then collisions)."""
        s = self.scenario
        fwd = P[:, None, :] + self.step_vec[None, :, :]  # (N, K, 2)
        mask = (
            (fwd[..., 0] >= 0.0)
            & (fwd[..., 0] <= s.width)
            & (fwd[..., 1] >= 0.0)
            & (fwd[..., 1] <= s.height)
        )
        if self.use_obstacles:
            o = self.obstacles
            a = np.broadcast_to(P[:, None, None, :], fwd.shape[:2] + (1, 2))
            dist = segment_distance(o[None, None, :, :2], a, fwd[:, :, None, :])
            viol = np.maximum(0.0, o[:, 2] + self.obstacle_margin - dist).sum(axis=-1)
            mask = _lexicographic(mask, viol)
        if self.collision_avoidance and len(P) > 1:
            pred = P + np.where(
                self.stopped[:, None], 0.0, s.speed * np.column_stack([np.cos(th), np.sin(th)])
            )
            d = np.sqrt(((fwd[:, :, None, :] - pred[None, None, :, :]) ** 2).sum(axis=-1))
            pen = np.maximum(0.0, self.rc - d)  # (N, K, N)
            idx = np.arange(len(P))
            pen[idx, :, idx] = 0.0
            mask = _lexicographic(mask, pen.sum(axis=-1))
        return mask

    def _actions(self, observations, world, P, th, n_cells):
        codec = self.codec
        out = {}
        centroids = None
        for agent in self.live_agents(observations):
            i = self.index[agent]
            k = int(self.out_k[i])
            self.stopped[i] = False
            if k >= 0:
                out[agent] = codec.encode_heading(float(self.thetas[k]), float(th[i]))
            elif k == NO_CANDIDATE:
                c = self.centre - P[i]
                out[agent] = codec.encode_heading(math.atan2(c[1], c[0]), float(th[i]))
            elif self.idle_mode == "lloyd" and n_cells:
                if centroids is None:
                    centroids = voronoi_centroids(world)
                c = centroids[i] - P[i]
                if math.hypot(c[0], c[1]) <= self.scenario.speed or not np.isfinite(c).all():
                    out[agent] = codec.encode_stay(float(th[i]))
                    self.stopped[i] = True
                else:
                    out[agent] = codec.encode_heading(math.atan2(c[1], c[0]), float(th[i]))
            elif self.idle_mode == "rendezvous" and (j := self._rendezvous_target(world)) >= 0:
                c = P[j] - P[i]
                if math.hypot(c[0], c[1]) <= self.scenario.speed:  # there, and nobody: drop it
                    self.visited[i, j] = world.step_count - world.position_age[j]
                    out[agent] = codec.encode_stay(float(th[i]))
                    self.stopped[i] = True
                else:
                    out[agent] = codec.encode_heading(math.atan2(c[1], c[0]), float(th[i]))
            else:
                out[agent] = codec.encode_stay(float(th[i]))
                self.stopped[i] = True
        return out

    def _rendezvous_target(self, world) -> int:
        """The teammate robot i (the view's robot) saw most recently but is not in contact with
        now, ties to the nearest, skipping sightings already reached; -1 if none (shared map)."""
        if world.shared:
            return -1
        i, age = world.index, world.position_age
        seen = world.step_count - age
        ok = (age > 0) & (seen != self.visited[i])
        ok[i] = False
        if not ok.any():
            return -1
        cand = np.flatnonzero(ok)
        d = np.hypot(*(world.positions[cand] - world.positions[i]).T)
        return int(cand[np.lexsort((d, age[cand]))[0]])

    # ------------------------------------------------------------------ geodesic variant
    def _frontier_logphi(self, world) -> tuple[np.ndarray, np.ndarray]:
        """The frontier cells the robot's view holds and log Phi on them (static or dynamic, plus
        the found mines' term when ``mine_gain`` is set)."""
        cells, flat = frontier_cells(world)
        if self.gain == "static":
            logphi = self.log_static[flat]
        else:
            with np.errstate(divide="ignore"):
                logphi = np.log(world.gain.ravel()[flat])
        if self.mine_gain > 0:
            found = world.mines[world.mines_found]
            logphi = add_mine_gain(
                logphi, cells, found, self.mine_gain, 1.0 / (2.0 * self.mine_gain_radius**2)
            )
        return cells, logphi

    def _geodesic_actions(self, observations, world):
        """§4a: per robot, DisCoverage over its geodesic cell's frontier with geodesic distances
        and path bearings; then the next waypoint towards the frontier cell that weighs most at
        the chosen heading; with ``collision_avoidance``, B3 applied to that motion (§4b)."""
        P, th = world.positions, world.headings
        cells, logphi = self._frontier_logphi(world)
        field = self.field
        speed = self.scenario.speed
        agents = self.live_agents(observations)
        need_all = self.idle_mode == "lloyd"  # centroids need every cell's owner
        field.compute(P, targets=None if need_all else cells)
        owner = field.owner(cells)
        self.last_exact = np.zeros(len(P), np.int64)
        wanted, idle = {}, []  # robot -> (heading, fraction) or None (stay)
        for agent in agents:
            i = self.index[agent]
            own = np.flatnonzero(owner == i)
            if len(own):
                wanted[i] = self._geodesic_step(i, own, cells, logphi, P, th)
            else:
                idle.append(agent)
        if idle and need_all and len(cells):
            _, labels = field.grids()
            free = self.field.free
        for agent in idle:
            i = self.index[agent]
            wanted[i] = None
            if self.idle_mode == "lloyd" and len(cells):
                region = np.argwhere(free & (labels == i))
                c = region.mean(axis=0) + 0.5 if len(region) else None
                if c is not None and math.hypot(*(c - P[i])) > speed:
                    cell = region[np.argmin(((region + 0.5 - c) ** 2).sum(axis=1))]
                    wanted[i] = geo.motion(field, i, cell, P, speed)
            elif self.idle_mode == "global" and len(cells):
                field.compute(P, sources=np.arange(len(P)) == i, targets=cells)
                reach = np.flatnonzero(field.owner(cells) == i)
                if len(reach):
                    wanted[i] = self._geodesic_step(i, reach, cells, logphi, P, th)
        if self.collision_avoidance:
            wanted = geo.avoid_collisions(
                wanted, P, th, self.stopped, field.free, field.obstacles, self.thetas, speed,
                self.codec, self.rc,
            )  # fmt: skip
        out = {}
        for i, m in wanted.items():
            self.stopped[i] = m is None
            out[self.agents[i]] = geo.encode(self.codec, m, th[i])
        return out

    def _geodesic_step(self, i, sel, cells, logphi, P, th):
        """Robot i's wanted motion (``geo.motion``) over the frontier cells ``sel`` (indices into
        ``cells``) of the field; None: stay."""
        field = self.field
        d = field.distance(cells[sel])
        lw = logphi[sel] - d * d / (2.0 * self.rho**2)
        ok = np.isfinite(lw)
        if not ok.any():  # every cell has Phi = 0: as with no cells, the robot stays
            return None
        sel, lw = sel[ok], np.ascontiguousarray(lw[ok])
        beta = np.ascontiguousarray(field.bearings(cells[sel]))
        nk = self.n_headings
        scores, valid = np.empty(nk), np.empty(nk, np.bool_)
        k, self.last_exact[i] = _decide_one(
            P[i, 0], P[i, 1], th[i], beta, lw, len(sel), lw.max(),
            np.ones(nk, np.bool_), self.thetas, 1.0 / (2.0 * self.sigma_theta**2),
            self.evaluation == "fast", *self.kernels, self.tie_tol, scores, valid,
        )  # fmt: skip
        delta = wrap_differences(beta - self.thetas[k])
        j = sel[np.argmax(lw - delta * delta / (2.0 * self.sigma_theta**2))]
        return geo.motion(field, i, cells[j], P, self.scenario.speed)


def voronoi_centroids(world) -> np.ndarray:
    """(N, 2) centroid of each robot's free Voronoi cell (uniform density; NaN if empty)."""
    labels = world.voronoi_labels()
    free = world.free
    n = world.n_robots
    lab = labels[free]
    ix, iy = np.nonzero(free)
    cnt = np.bincount(lab, minlength=n).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = np.bincount(lab, weights=ix + 0.5, minlength=n) / cnt
        cy = np.bincount(lab, weights=iy + 0.5, minlength=n) / cnt
    return np.column_stack([cx, cy])
