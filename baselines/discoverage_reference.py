"""Reference and one-robot entry points of DisCoverage (``baselines.discoverage``), for tests and
benchmarks only: the controller never calls them.

``exact_log_scores`` and ``select_from_log_scores`` are plain numpy restatements of the score and
the selection rule (the oracle of the numba kernels); ``choose_heading`` runs the kernel for one
robot; ``score_bounds`` exposes the fast evaluation's estimate, error bound and exact values.
"""

from __future__ import annotations

import math

import numpy as np

from baselines._common import check_choice
from baselines.discoverage import (
    DIST_TOL,
    EVALUATIONS,
    NO_CANDIDATE,
    _exact_score,
    _gather,
    _histogram_bounds,
    bin_kernels,
    candidate_headings,
    decide_all,
)
from mrcov_env.core.geometry import wrap_difference, wrap_differences


def choose_heading(
    position,
    heading,
    cells,
    logphi,
    allowed=None,
    *,
    n_headings=72,
    sigma_theta=0.5,
    rho=10.0,
    evaluation="fast",
    n_bins=720,
    tie_tol=1e-9,
):
    """One robot's DisCoverage choice over ``cells`` (n, 2) with ``logphi`` (n,) = log Phi.

    Returns ``(k, n_exact)``: the candidate index (NO_CELLS / NO_CANDIDATE codes when there is
    nothing to choose) and how many candidates were evaluated exactly.
    """
    check_choice("evaluation", evaluation, EVALUATIONS)
    thetas = candidate_headings(n_headings)
    if allowed is None:
        allowed = np.ones(n_headings, bool)
    q = np.asarray(cells, np.float64).reshape(-1, 2) + 0.5
    out_k = np.zeros(1, np.int64)
    out_e = np.zeros(1, np.int64)
    decide_all(
        np.asarray(position, np.float64).reshape(1, 2),
        np.array([float(heading)]),
        np.ascontiguousarray(q[:, 0]),
        np.ascontiguousarray(q[:, 1]),
        np.asarray(logphi, np.float64),
        np.zeros(len(q), np.int32),
        np.array([-1], np.int64),
        np.asarray(allowed, np.bool_).reshape(1, -1),
        thetas,
        1.0 / (2.0 * sigma_theta**2),
        1.0 / (2.0 * rho**2),
        evaluation == "fast",
        *bin_kernels(n_headings, n_bins, float(sigma_theta)),
        float(tie_tol),
        out_k,
        out_e,
    )
    return int(out_k[0]), int(out_e[0])


def score_bounds(position, cells, logphi, *, n_headings=72, sigma_theta=0.5, rho=10.0, n_bins=720):
    """``(A, E, S)``, each (K,): the fast estimate, its error bound and the exact value of
    ``H_k / e^m`` (``m = max_q log w_q``); ``|S - A| <= E`` is what makes the fast choice exact."""
    thetas = candidate_headings(n_headings)
    q = np.asarray(cells, np.float64).reshape(-1, 2) + 0.5
    beta = np.empty(len(q))
    lw = np.empty(len(q))
    n, m = _gather(
        float(position[0]),
        float(position[1]),
        np.ascontiguousarray(q[:, 0]),
        np.ascontiguousarray(q[:, 1]),
        np.asarray(logphi, np.float64),
        np.zeros(len(q), np.int32),
        -1,
        1.0 / (2.0 * rho**2),
        beta,
        lw,
    )
    A = np.zeros(n_headings)
    E = np.zeros(n_headings)
    _histogram_bounds(beta, lw, n, m, *bin_kernels(n_headings, n_bins, float(sigma_theta)), A, E)
    c = 1.0 / (2.0 * sigma_theta**2)
    S = np.array([_exact_score(beta, lw, n, m, t, c) for t in thetas])
    return A, E, S


def exact_log_scores(position, cells, logphi, thetas, sigma_theta=0.5, rho=10.0):
    """Plain numpy reference: ``log H(theta_k)`` for every candidate (logsumexp over the cells).

    ``cells``: (n, 2) cell indices (centres at +0.5), ``logphi``: (n,) log Phi at those cells.
    """
    from scipy.special import logsumexp

    q = np.asarray(cells, np.float64) + 0.5
    dx, dy = q[:, 0] - position[0], q[:, 1] - position[1]
    beta = np.arctan2(dy, dx)
    lw = np.asarray(logphi, np.float64) - (dx * dx + dy * dy) / (2.0 * rho**2)
    keep = lw > -np.inf
    d = beta[keep][None, :] - np.asarray(thetas)[:, None]
    d = wrap_differences(d)
    return logsumexp(lw[keep][None, :] - d * d / (2.0 * sigma_theta**2), axis=1)


def select_from_log_scores(log_scores, allowed, thetas, heading, tie_tol=1e-9) -> int:
    """The selection rule on exact ``log H`` (numpy): best allowed, ties within ``tie_tol``
    relative to the candidate closest to ``heading``, then the lowest index; -2 if none allowed."""
    ls = np.where(allowed, log_scores, -np.inf)
    if not np.isfinite(ls).any():
        return NO_CANDIDATE
    tie = allowed & (ls >= ls.max() + math.log1p(-tie_tol))
    d = np.abs(np.array([wrap_difference(float(t) - heading) for t in thetas]))
    d = np.where(tie, d, np.inf)
    return int(np.flatnonzero(d <= d.min() + DIST_TOL)[0])
