"""S2 lawnmower / boustrophedon (``docs/controllers.md`` S2).

The map is split into N vertical strips of width ``width / N``; robot i sweeps strip i. Lanes sit
at ``x = x_lo + s/2 + k s`` with the last one clamped to ``x_hi - s/2`` (one lane at the strip's
centre if the strip is narrower than s), lane spacing ``s = overlap * 2 R_vis`` (0.95 * 2 * 20 =
38 m). A robot transits straight to ``(x_0, 1)``, then travels y from 1 to ``height - 1`` and back,
alternating, lane after lane, at full speed; then it stays put. Going to y = 1 rather than s/2 is
what covers the corners. No gaps requires ``s <= 2 sqrt(R^2 - v^2 / 4)`` (checked on reset).

A waypoint counts as reached within 1e-3 m when the robot can shorten its last step
(``speed_control`` or holonomic kinematics); at constant speed, within ``speed / 2`` (the closest a
robot that always moves ``speed`` can get), so it may overshoot a lane end by up to half a step.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from baselines._common import ScriptedPolicy, check_positive


def lane_positions(x_lo: float, x_hi: float, spacing: float) -> np.ndarray:
    """Lane x coordinates of one strip."""
    width = x_hi - x_lo
    if width <= spacing:
        return np.array([0.5 * (x_lo + x_hi)])
    n = math.ceil((width - spacing) / spacing - 1e-9) + 1
    xs = x_lo + spacing / 2.0 + spacing * np.arange(n)
    xs[-1] = x_hi - spacing / 2.0
    return xs


def strip_waypoints(x_lo: float, x_hi: float, height: float, spacing: float) -> np.ndarray:
    """(M, 2) waypoints of one strip: up the first lane from y = 1, down the next, ..."""
    pts = []
    lo, hi = 1.0, height - 1.0
    for k, x in enumerate(lane_positions(x_lo, x_hi, spacing)):
        ends = (lo, hi) if k % 2 == 0 else (hi, lo)
        pts.extend([(x, ends[0]), (x, ends[1])])
    return np.array(pts, np.float64)


class Lawnmower(ScriptedPolicy):
    """Boustrophedon sweep of one vertical strip per robot; ``overlap`` sets the lane spacing
    ``overlap * 2 * vision_radius`` (0.95)."""

    name = "lawnmower"

    def __init__(self, *, overlap: float = 0.95):
        check_positive("overlap", overlap)
        self.overlap = float(overlap)

    def reset(self, env, seed):
        super().reset(env, seed)
        s = self.scenario
        n = s.n_robots
        self.spacing = self.overlap * 2.0 * s.vision_radius
        limit = 2.0 * math.sqrt(max(s.vision_radius**2 - s.speed**2 / 4.0, 0.0))
        if self.spacing > limit + 1e-9:
            warnings.warn(
                f"lawnmower lane spacing {self.spacing:g} m > 2 sqrt(R^2 - v^2/4) = "
                f"{limit:g} m: the sweep will leave gaps",
                stacklevel=2,
            )
        strip = s.width / n
        self.waypoints = [
            strip_waypoints(i * strip, (i + 1) * strip, s.height, self.spacing) for i in range(n)
        ]
        self.next = np.zeros(n, np.int64)
        self.tol = 1e-3 if self.codec.can_stop else s.speed / 2.0

    def act(self, observations, world):
        s = self.scenario
        P, th = world.positions, world.headings
        out = {}
        for agent in self.live_agents(observations):
            i = self.index[agent]
            wps = self.waypoints[i]
            while self.next[i] < len(wps) and np.hypot(*(wps[self.next[i]] - P[i])) <= self.tol:
                self.next[i] += 1
            if self.next[i] >= len(wps):
                out[agent] = self.codec.encode_stay(float(th[i]))
                continue
            d = wps[self.next[i]] - P[i]
            dist = math.hypot(d[0], d[1])
            out[agent] = self.codec.encode_heading(
                math.atan2(d[1], d[0]), float(th[i]), min(1.0, dist / s.speed)
            )
        return out
