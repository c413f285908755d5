"""B5 gradient coverage (Gusrialdi, Hatanaka and Fujita 2008; thesis ch. 4), ``docs/controllers.md`` B5.

The team objective is ``F = sum_q phi(q) P(q)`` with ``P(q) = 1 - prod_k (1 - p_k(q))`` and, for
exploration, ``phi = Phi * U`` (``U = 1`` on unexplored free cells). Each robot ascends its own
partial gradient:

- **B5a, sector sensor** (anisotropic): ``p(q) = (d - R)^2 (alpha - Theta)^2 / (R^2 Theta^2)`` on
  ``{d <= R, alpha <= Theta}`` with the *unsigned* angle ``alpha = arccos(l / d)``; the exact
  gradient in (x, y, theta) is the sum over the robot's sector of ``phi * prod_{k != i} (1 - p_k)
  * dp_i/dxi`` (p vanishes to second order on the sector's edge: no boundary terms).
  ``sector_objective`` / ``sector_gradient``.
- **B5b, disk sensor** (isotropic, p = 1 inside the disk): the interior gradient is zero, so the
  gradient is the boundary integral ``(2 pi R / M) sum_m phi(q_m) prod_{k != i}(1 - p_k(q_m))
  u(psi_m)`` over ``q_m = s_i + R u(psi_m)``, M = 72; ``dF/dtheta = 0``.
  ``disk_objective`` / ``disk_gradient``.

**Update** (holonomic kinematics, the method's own): a step of ``min(v, beta |g_xy|)`` along
``g_xy``, the yaw ``omega = clip(gamma dF/dtheta, +-max_yaw)`` (``max_yaw`` = pi/8); the action is
``(u_x / speed, u_y / speed, omega / max_turn_rate)``. ``beta`` and ``gamma`` default to the values
that make the first step (the largest over the team, at the first step with a non-zero gradient)
``v`` long, and ``gamma = beta / R^2`` (a turn by dtheta moves the sector's far edge by R dtheta, so
this is plain gradient ascent in the metric ``dx^2 + dy^2 + R^2 dtheta^2``). At t = 0 a rotationally
symmetric start gives ``dF/dtheta = 0``, so calibrating gamma on the first step would divide by
zero.

**Unicycle conversion.** A unicycle cannot move sideways or turn its sensor independently of its
path, so it *heads along the gradient direction* ``atan2(g_y, g_x)``, with speed
``min(v, beta |g_xy|)`` under ``speed_control`` (full speed otherwise); the ``dF/dtheta`` term is
not used (the sensor faces the direction of travel).

**Exploration.** When ``|g_xy| < eps`` the robot takes one S3 nearest-frontier step instead
(B5: the pure method converges to a static deployment). ``eps`` defaults to ``eps_rel`` (0.25)
times the calibrating gradient norm, i.e. a gradient step shorter than a quarter of ``v`` is
replaced by a frontier step. The frontier step is the S3 one (see ``nearest_frontier``).
"""

from __future__ import annotations

import math

import numpy as np

from baselines._common import ScriptedPolicy, check_choice, check_positive, frontier_cells
from baselines.nearest_frontier import nearest_frontier
from mrcov_env.core.geometry import sector_qualities

SENSORS = ("disk", "sector")
GAINS = ("static", "total")


# ---------------------------------------------------------------------------- sector (B5a)
def sector_quality(q: np.ndarray, s: np.ndarray, theta: float, R: float, Theta: float):
    """p(q) of a sector sensor at pose (s, theta) for points ``q`` (..., 2)."""
    dx, dy = q[..., 0] - s[0], q[..., 1] - s[1]
    return sector_qualities(dx, dy, math.cos(theta), math.sin(theta), R, Theta)


def _cell_centres(shape):
    ix, iy = np.meshgrid(np.arange(shape[0]) + 0.5, np.arange(shape[1]) + 0.5, indexing="ij")
    return np.stack([ix, iy], axis=-1)


def sector_objective(positions, headings, phi, R, Theta) -> float:
    """F = sum_q phi(q) (1 - prod_k (1 - p_k(q))) over the cell centres of the grid ``phi``."""
    q = _cell_centres(phi.shape)
    miss = np.ones(phi.shape)
    for s, th in zip(np.asarray(positions, float), np.asarray(headings, float), strict=True):
        miss *= 1.0 - sector_quality(q, s, float(th), R, Theta)
    return float((phi * (1.0 - miss)).sum())


def sector_gradient(i, positions, headings, phi, R, Theta) -> np.ndarray:
    """Exact (dF/dx_i, dF/dy_i, dF/dtheta_i) of ``sector_objective`` (docs/controllers.md B5a).

    Only the cells of robot i's bounding box can contribute; neighbours farther than 2R cannot
    overlap its sector. Cells with d < 1e-6 are skipped; the alpha terms vanish when |z| < 1e-9.
    """
    P = np.asarray(positions, float)
    H = np.asarray(headings, float)
    s, th = P[i], float(H[i])
    w, h = phi.shape
    x0, x1 = max(0, math.floor(s[0] - R - 0.5)), min(w, math.ceil(s[0] + R + 0.5))
    y0, y1 = max(0, math.floor(s[1] - R - 0.5)), min(h, math.ceil(s[1] + R + 0.5))
    if x0 >= x1 or y0 >= y1:
        return np.zeros(3)
    gx, gy = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5, indexing="ij")
    q = np.stack([gx, gy], axis=-1)
    f = phi[x0:x1, y0:y1].astype(np.float64)
    for k in range(len(P)):
        if k != i and np.hypot(*(P[k] - s)) < 2.0 * R:
            f = f * (1.0 - sector_quality(q, P[k], float(H[k]), R, Theta))
    dx, dy = gx - s[0], gy - s[1]
    d = np.hypot(dx, dy)
    ch, sh = math.cos(th), math.sin(th)
    l = dx * ch + dy * sh
    z = -dx * sh + dy * ch
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha = np.arccos(np.clip(l / d, -1.0, 1.0))
    inside = (d >= 1e-6) & (d <= R) & (alpha <= Theta) & (f != 0.0)
    if not inside.any():
        return np.zeros(3)
    f, dx, dy, d, l, z, alpha = (a[inside] for a in (f, dx, dy, d, l, z, alpha))
    norm = R * R * Theta * Theta
    dp_dd = 2.0 * (d - R) * (alpha - Theta) ** 2 / norm
    dp_da = 2.0 * (d - R) ** 2 * (alpha - Theta) / norm
    az = np.abs(z)
    ok = az >= 1e-9
    safe = np.where(ok, az, 1.0)
    da_dx = np.where(ok, (ch - l * dx / (d * d)) / safe, 0.0)
    da_dy = np.where(ok, (sh - l * dy / (d * d)) / safe, 0.0)
    da_dth = np.where(ok, -np.sign(z), 0.0)
    return np.array(
        [
            (f * (dp_dd * (-dx / d) + dp_da * da_dx)).sum(),
            (f * (dp_dd * (-dy / d) + dp_da * da_dy)).sum(),
            (f * dp_da * da_dth).sum(),
        ]
    )


# ---------------------------------------------------------------------------- disk (B5b)
def disk_objective(i, positions, R, phi_fn, n_radial=200, n_angular=720) -> float:
    """Robot i's part of the continuous isotropic objective: ``integral over D(s_i, R) of
    phi(x) prod_{k != i} (1 - 1[x in D_k]) dx`` (midpoint polar quadrature); its gradient in s_i
    is the boundary integral of ``disk_gradient``. ``phi_fn`` maps points (..., 2) to values."""
    P = np.asarray(positions, float)
    r = (np.arange(n_radial) + 0.5) * (R / n_radial)
    psi = (np.arange(n_angular) + 0.5) * (2.0 * math.pi / n_angular)
    x = P[i] + r[:, None, None] * np.stack([np.cos(psi), np.sin(psi)], axis=-1)[None]
    val = phi_fn(x) * _others_miss(x, P, i, R)
    return float((val * r[:, None]).sum() * (R / n_radial) * (2.0 * math.pi / n_angular))


def _others_miss(x, P, i, R):
    miss = np.ones(x.shape[:-1])
    for k in range(len(P)):
        if k != i:
            miss *= ((x - P[k]) ** 2).sum(axis=-1) > R * R
    return miss


def disk_gradient(i, positions, R, phi_fn, n_boundary=72) -> np.ndarray:
    """(dF/dx_i, dF/dy_i, 0): ``(2 pi R / M) sum_m phi(q_m) prod_{k != i}(1 - p_k(q_m))
    u(psi_m)`` with ``q_m = s_i + R u(psi_m)``, ``psi_m = 2 pi m / M`` (docs/controllers.md B5b)."""
    P = np.asarray(positions, float)
    psi = 2.0 * math.pi * np.arange(n_boundary) / n_boundary
    u = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    q = P[i] + R * u
    val = phi_fn(q) * _others_miss(q, P, i, R)
    g = (2.0 * math.pi * R / n_boundary) * (val[:, None] * u).sum(axis=0)
    return np.array([g[0], g[1], 0.0])


def grid_sampler(phi: np.ndarray):
    """phi_fn for a cell grid: the value of the cell containing each point (0 off the map)."""
    w, h = phi.shape

    def fn(x):
        ix = np.floor(x[..., 0]).astype(np.int64)
        iy = np.floor(x[..., 1]).astype(np.int64)
        ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        return np.where(ok, phi[np.clip(ix, 0, w - 1), np.clip(iy, 0, h - 1)], 0.0)

    return fn


# ---------------------------------------------------------------------------- the policy
class GradientCoverage(ScriptedPolicy):
    """Gradient ascent of the coverage objective (docs/controllers.md B5), with nearest-frontier steps
    when the gradient vanishes.

    Parameters (keyword only; None = from the scenario or auto-calibrated):
        sensor: "sector" (B5a) or "disk" (B5b); None = ``scenario.sensor``.
        radius, half_angle: R and Theta; None = ``vision_radius`` and ``sensor_half_angle``.
        beta: step gain; None = calibrated on the first non-zero gradient (the team's largest
            first step is v long).
        gamma: yaw gain; None = ``beta / R^2`` (gradient ascent in the metric
            ``dx^2 + dy^2 + R^2 dtheta^2``: a turn by dtheta moves the sector's far edge R dtheta).
        eps: |grad_xy F| below which a nearest-frontier step is taken; None = ``eps_rel`` times
            the calibrating gradient norm.
        eps_rel: 0.25.
        max_yaw: yaw limit per step (pi / 8).
        n_boundary: M, boundary samples of the disk gradient (72).
        gain: "static" (Phi_static) or "total" (``world.gain``) for Phi.
    """

    name = "gradient"

    def __init__(
        self,
        *,
        sensor: str | None = None,
        radius: float | None = None,
        half_angle: float | None = None,
        beta: float | None = None,
        gamma: float | None = None,
        eps: float | None = None,
        eps_rel: float = 0.25,
        max_yaw: float = math.pi / 8,
        n_boundary: int = 72,
        gain: str = "static",
    ):
        if sensor is not None:
            check_choice("sensor", sensor, SENSORS)
        check_choice("gain", gain, GAINS)
        for name, v in (
            ("radius", radius),
            ("half_angle", half_angle),
            ("beta", beta),
            ("gamma", gamma),
            ("eps", eps),
        ):
            if v is not None:
                check_positive(name, v)
        check_positive("eps_rel", eps_rel)
        check_positive("max_yaw", max_yaw)
        check_positive("n_boundary", n_boundary, integer=True)
        self.sensor = sensor
        self.radius = radius
        self.half_angle = half_angle
        self.beta = beta
        self.gamma = gamma
        self.eps = eps
        self.eps_rel = float(eps_rel)
        self.max_yaw = float(max_yaw)
        self.n_boundary = int(n_boundary)
        self.gain = gain

    def reset(self, env, seed):
        super().reset(env, seed)
        s = self.scenario
        self.sensor_ = self.sensor or s.sensor
        self.R = float(self.radius or s.vision_radius)
        self.Theta = float(self.half_angle or s.sensor_half_angle)
        self.beta_, self.gamma_, self.eps_ = self.beta, self.gamma, self.eps
        base = getattr(env, "unwrapped", env)
        self.free = base.world.free
        if self.gain == "static":
            self.phi_static = base.world.gain_static
        self.last_mode = np.zeros(s.n_robots, np.int8)  # 1 gradient step, 2 frontier step, 0 stay

    def density(self, world) -> np.ndarray:
        """phi = Phi * U on the grid (U = 1 on unexplored free cells)."""
        gain = self.phi_static if self.gain == "static" else world.gain
        return np.where(self.free & ~world.explored, gain, 0.0)

    def gradients(self, world, phi: np.ndarray) -> np.ndarray:
        """(N, 3) partial gradients (x, y, theta) of F for every robot (robot i's own view: its
        row only, the others zero)."""
        P, H = world.positions, world.headings
        robots = range(len(P)) if world.shared else (world.index,)
        g = np.zeros((len(P), 3))
        if self.sensor_ == "sector":
            for i in robots:
                g[i] = sector_gradient(i, P, H, phi, self.R, self.Theta)
            return g
        fn = grid_sampler(phi)
        for i in robots:
            g[i] = disk_gradient(i, P, self.R, fn, self.n_boundary)
        return g

    def _calibrate(self, g: np.ndarray) -> None:
        v = self.scenario.speed
        gxy = np.hypot(g[:, 0], g[:, 1]).max()
        if self.beta_ is None and gxy > 0:
            self.beta_ = v / gxy
        if self.eps_ is None and gxy > 0:
            self.eps_ = self.eps_rel * gxy
        if self.gamma_ is None and self.beta_ is not None:
            self.gamma_ = self.beta_ / self.R**2

    per_robot_state = ("last_mode",)

    def act(self, observations, world):
        """Every live robot's action; each robot's own view under limited communication (the
        gains beta, gamma, eps are calibrated once, on the first view that has a gradient)."""
        return self.act_each(observations, world, self._act)

    def _act(self, observations, world):
        s = self.scenario
        v = s.speed
        P, H = world.positions, world.headings
        g = self.gradients(world, self.density(world))
        self._calibrate(g)
        targets = None
        out = {}
        for agent in self.live_agents(observations):
            i = self.index[agent]
            norm = math.hypot(g[i, 0], g[i, 1])
            th = float(H[i])
            if self.beta_ is not None and norm >= self.eps_:
                step = min(v, self.beta_ * norm)
                omega = 0.0
                if self.gamma_ is not None:
                    omega = float(np.clip(self.gamma_ * g[i, 2], -self.max_yaw, self.max_yaw))
                ux, uy = step * g[i, 0] / norm, step * g[i, 1] / norm
                out[agent] = self.codec.encode_velocity(ux, uy, omega, th)
                self.last_mode[i] = 1
                continue
            if targets is None:
                cells, _ = frontier_cells(world)
                targets = nearest_frontier(
                    world, P, cells, min_distance=0.0 if self.codec.can_stop else v
                )
            t = targets[i]
            if not np.isfinite(t).all():
                out[agent] = self.codec.encode_stay(th)
                self.last_mode[i] = 0
            else:
                dx, dy = t[0] - P[i, 0], t[1] - P[i, 1]
                out[agent] = self.codec.encode_heading(
                    math.atan2(dy, dx), th, min(1.0, math.hypot(dx, dy) / v)
                )
                self.last_mode[i] = 2
        return out
