"""The differential-drive dynamic model (``kinematics="diffdrive"``), its integrator and the
low-level controller that tracks the env's heading-rate action with wheel torques.

**Model** (thesis §2, eq. 2.7-2.17), wheel angles ``q = (q_R, q_L)``::

    M q'' + h(q') q' + F_v q' + F_s sgn(q') = tau
    v = R / 2 (q'_R + q'_L),  omega = R / (2 L) (q'_R - q'_L),  (x, y, theta)' = (v cos, v sin, omega)

with M of eq. 2.9-2.12 (:func:`mrcov_env.scenario.diffdrive_mass_matrix`; x_c = 0, y_c =
``cog_offset``) and ``h12 = -h21 = (q'_R - q'_L) R^3 / (2 L) m y_c`` (eq. 2.14), both as written
in the thesis (a Lagrangian derivation gives ``R^2 m_w / 2`` in M11 and M22, and eq. 2.14 is a
length short of a torque; kept, as the thesis's model). ``h`` is skew-symmetric, so it does no
work: with zero torque the kinetic energy ``q'^T M q' / 2`` can only fall.

**Time.** One env step is ``STEP_DURATION`` = 1 s (so ``speed`` is in m/s and ``max_turn_rate``
in rad/s), integrated in ``SUBSTEPS`` = 10 fixed sub-steps of 0.1 s. A sub-step updates the wheel
speeds first (``wheel_step``: the trapezoidal rule for the viscous and Coriolis terms, the static
friction as a set-valued force, ``sgn(0)`` anything in [-1, 1], so that a wheel sticks instead of
chattering about zero), then the pose with the mean of the old and new speeds along the
mid-sub-step heading: second order without static friction, and away from contacts it never gains
energy with zero torque, whatever the parameters (``tests/test_dynamics.py`` checks both and the
error against ``scipy``'s ``solve_ivp``).

**Contacts** reuse the unicycle's handling, sub-step by sub-step: the map edge clamps a move and
an obstacle stops it at contact (``kernels.advance``), a map file's wall 1 um short of its cell
(``walls.wall_hit``); each stops the translation (the wheels keep their speed difference, so the
robot can still turn away).

**Controller** (``action_mode="heading"``): the action's turn and speed over the step give
references ``omega* = turn / STEP_DURATION``, ``v* = speed / STEP_DURATION``, hence wheel speeds
``q'* = ((v* + L omega*) / R, (v* - L omega*) / R)``. Every sub-step the torques are the computed
torque ``tau = M (q'* - q') / TRACKING_TIME + h(q') q' + F_v q' + F_s sgn(q'*)``, each clipped to
``±max_torque``: unsaturated, the wheel speeds approach their references exponentially with time
constant ``TRACKING_TIME``. It runs inside the integrator (it needs the wheel speeds of every
sub-step), hence here rather than in ``mrcov_env.actions``; its gain scales with M, so sub-step /
TRACKING_TIME = 0.4 keeps it stable whatever the masses and inertias. With ``action_mode="torque"`` the
action's two values times ``max_torque`` are (tau_R, tau_L), held for the whole step.

The wheel speeds are world state (``World.wheel_speeds``, zero at reset); the observation does
not include them (a policy sees the motion in consecutive poses).
"""

import math

import numpy as np
from numba import njit

from mrcov_env.core.geometry import wrap_angle
from mrcov_env.core.kernels import advance
from mrcov_env.core.walls import wall_hit
from mrcov_env.scenario import Scenario, diffdrive_mass_matrix

STEP_DURATION = 1.0  # seconds of simulated time per env step
SUBSTEPS = 10  # fixed integration sub-steps per env step
TRACKING_TIME = 0.25  # seconds: the time constant of the heading-rate controller

# Layout of the model array (float64) the kernels read.
R, L, M11, M12, M22, CORIOLIS, F_V, F_S, TAU_MAX = range(9)


def model_array(s: Scenario) -> np.ndarray:
    """The scenario's model constants, laid out as the indices above (CORIOLIS: h12 / (q'_R -
    q'_L) = R^3 / (2 L) m y_c, eq. 2.14)."""
    m11, m12, m22 = diffdrive_mass_matrix(s)
    coriolis = s.wheel_radius**3 / (2.0 * s.axle_half_length) * s.mass * s.cog_offset
    return np.array(
        [s.wheel_radius, s.axle_half_length, m11, m12, m22, coriolis, s.viscous_friction,
         s.static_friction, s.max_torque],
        np.float64,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def _sticking_solve(a00, a01, a10, a11, b0, b1, f):
    """The v with ``A v + f s = b``, ``s_j = sgn(v_j)`` and any ``s_j`` in [-1, 1] where v_j = 0.

    A's symmetric part is positive definite, so exactly one v solves it: of the nine cases (each
    wheel sliding backwards, stuck or sliding forwards) the one whose solution is consistent, the
    least inconsistent one under rounding (ties: stuck first).
    """
    if f == 0.0:
        det = a00 * a11 - a01 * a10
        return (a11 * b0 - a01 * b1) / det, (a00 * b1 - a10 * b0) / det
    best, v0, v1 = np.inf, 0.0, 0.0
    for c0 in (0.0, -1.0, 1.0):
        for c1 in (0.0, -1.0, 1.0):
            if c0 != 0.0 and c1 != 0.0:
                r0, r1 = b0 - f * c0, b1 - f * c1
                det = a00 * a11 - a01 * a10
                u0, u1 = (a11 * r0 - a01 * r1) / det, (a00 * r1 - a10 * r0) / det
                bad = max(0.0, -c0 * u0) * a00 + max(0.0, -c1 * u1) * a11
            elif c0 != 0.0:
                u0, u1 = (b0 - f * c0) / a00, 0.0
                bad = max(0.0, -c0 * u0) * a00 + max(0.0, abs(b1 - a10 * u0) - f)
            elif c1 != 0.0:
                u0, u1 = 0.0, (b1 - f * c1) / a11
                bad = max(0.0, -c1 * u1) * a11 + max(0.0, abs(b0 - a01 * u1) - f)
            else:
                u0, u1 = 0.0, 0.0
                bad = max(0.0, abs(b0) - f) + max(0.0, abs(b1) - f)
            if bad < best:
                best, v0, v1 = bad, u0, u1
    return v0, v1


@njit(cache=True, nogil=True)
def wheel_step(qr, ql, tau_r, tau_l, model, dt):
    """Wheel speeds after one sub-step of ``dt`` s from (qr, ql) under torques (tau_r, tau_l).

    The viscous and Coriolis terms by the trapezoidal rule, ``(M + dt/2 (F_v + H)) u = (M - dt/2
    (F_v + H)) q' + dt tau`` with ``H = h(q')`` at an explicit half-step prediction of the speeds
    (second order; ``H`` is skew, so the step cannot gain energy), then the static friction
    ``q'+ = argmin_w |w - u|_M^2 / 2 + dt F_s |w|_1``: a constant opposing torque while a wheel
    slides, zero speed when the friction can hold it (``_sticking_solve``).
    """
    m11, m12, m22 = model[M11], model[M12], model[M22]
    fv, k = model[F_V], model[CORIOLIS]
    det = m11 * m22 - m12 * m12
    h12 = k * (qr - ql)
    gr = tau_r - h12 * ql - fv * qr - model[F_S] * np.sign(qr)
    gl = tau_l + h12 * qr - fv * ql - model[F_S] * np.sign(ql)
    pr = qr + 0.5 * dt * (m22 * gr - m12 * gl) / det
    pl = ql + 0.5 * dt * (m11 * gl - m12 * gr) / det
    h = 0.5 * dt * k * (pr - pl)
    c = 0.5 * dt * fv
    b0 = (m11 - c) * qr + (m12 - h) * ql + dt * tau_r
    b1 = (m12 + h) * qr + (m22 - c) * ql + dt * tau_l
    ur, ul = _sticking_solve(m11 + c, m12 + h, m12 - h, m22 + c, b0, b1, 0.0)
    return _sticking_solve(
        m11, m12, m12, m22, m11 * ur + m12 * ul, m12 * ur + m22 * ul, model[F_S] * dt
    )


@njit(cache=True, nogil=True)
def tracking_torques(qr, ql, v_ref, w_ref, model):
    """The heading-rate controller's wheel torques (module docstring), clipped to ±max_torque."""
    r, half = model[R], model[L]
    er = (v_ref + half * w_ref) / r - qr
    el = (v_ref - half * w_ref) / r - ql
    h12 = model[CORIOLIS] * (qr - ql)
    fv, fs, top = model[F_V], model[F_S], model[TAU_MAX]
    tr = (model[M11] * er + model[M12] * el) / TRACKING_TIME + h12 * ql + fv * qr
    tl = (model[M12] * er + model[M22] * el) / TRACKING_TIME - h12 * qr + fv * ql
    tr += fs * np.sign(v_ref + half * w_ref)
    tl += fs * np.sign(v_ref - half * w_ref)
    return min(max(tr, -top), top), min(max(tl, -top), top)


@njit(cache=True, nogil=True)
def move_diffdrive(
    positions,
    headings,
    wheel_speeds,
    controls,
    torque_mode,
    model,
    substeps,
    width,
    height,
    obstacles,
    walls,
    distance,
    blocked,
):
    """Advance every robot by one env step of ``STEP_DURATION`` s in ``substeps`` sub-steps, in
    place; fills ``distance`` (metres moved) and ``blocked`` (stopped by an obstacle or a wall).
    ``walls``: the map's blocked cells (bool ``[ix, iy]``), an empty (0, 0) grid if it has none.

    ``controls`` (N, 2): (turn [rad], speed [m]) over the step, tracked by ``tracking_torques``, or
    with ``torque_mode`` the wheel torques (tau_R, tau_L) [N m].
    """
    dt = STEP_DURATION / substeps
    r, two_l = model[R], 2.0 * model[L]
    for i in range(positions.shape[0]):
        moved = 0.0
        hit_any = False
        qr, ql = wheel_speeds[i, 0], wheel_speeds[i, 1]
        for _ in range(substeps):
            if torque_mode:
                tau_r, tau_l = controls[i, 0], controls[i, 1]
            else:
                w_ref = controls[i, 0] / STEP_DURATION
                v_ref = controls[i, 1] / STEP_DURATION
                tau_r, tau_l = tracking_torques(qr, ql, v_ref, w_ref, model)
            sr, sl = qr + ql, qr - ql
            qr, ql = wheel_step(qr, ql, tau_r, tau_l, model, dt)
            v = r * (sr + qr + ql) / 4.0  # the mean of the old and new speeds
            w = r * (sl + qr - ql) / (2.0 * two_l)
            mid = headings[i] + 0.5 * w * dt
            headings[i] = wrap_angle(headings[i] + w * dt)
            x0, y0 = positions[i, 0], positions[i, 1]
            d, hit, clamped = advance(
                positions, i, v * dt * math.cos(mid), v * dt * math.sin(mid), width, height,
                obstacles,
            )  # fmt: skip
            if walls.shape[0] > 0 and d > 0.0:
                dx, dy = positions[i, 0] - x0, positions[i, 1] - y0
                t = wall_hit(x0, y0, dx, dy, walls)
                if t <= 1.0:  # as walls.stop_at_walls: 1 um short of the blocked cell
                    t = max(0.0, t - 1e-6 / d)
                    positions[i, 0], positions[i, 1] = x0 + t * dx, y0 + t * dy
                    d *= t
                    hit = True
            if hit or clamped:  # the translation stops, the turn goes on
                spin = (qr - ql) / 2.0
                qr, ql = spin, -spin
            moved += d
            hit_any = hit_any or hit
        wheel_speeds[i, 0], wheel_speeds[i, 1] = qr, ql
        distance[i] = moved
        blocked[i] = hit_any
