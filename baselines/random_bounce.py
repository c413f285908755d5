"""S1 random-bounce and S1b uniform random walk (``docs/controllers.md`` S1).

``mode="bounce"`` (S1): keep the heading; draw a new uniform heading only when the next step would
leave the map (redrawn until it stays inside). ``mode="uniform"`` (S1b): a new uniform heading every
step, a Brownian lower bound. The generator is seeded from ``reset``'s seed (a stream separate
from the env's own), so a seed gives the same run every time.
"""

from __future__ import annotations

import math

import numpy as np

from baselines._common import ScriptedPolicy, check_choice

MODES = ("bounce", "uniform")
_SEED_TAG = 0x5EED_B0  # keeps the policy's stream apart from the env's default_rng(seed)


class RandomBounce(ScriptedPolicy):
    """Random-bounce (``mode="bounce"``) or uniform random headings (``mode="uniform"``)."""

    name = "random"

    def __init__(self, *, mode: str = "bounce"):
        check_choice("mode", mode, MODES)
        self.mode = mode

    def reset(self, env, seed):
        super().reset(env, seed)
        self.rng = np.random.default_rng(None if seed is None else [int(seed), _SEED_TAG])
        self.direction = None

    def _inside(self, p, theta) -> bool:
        s = self.scenario
        x = p[0] + s.speed * math.cos(theta)
        y = p[1] + s.speed * math.sin(theta)
        return 0.0 <= x <= s.width and 0.0 <= y <= s.height

    def act(self, observations, world):
        P, th = world.positions, world.headings
        if self.direction is None:
            self.direction = th.copy()
        out = {}
        for agent in self.live_agents(observations):
            i = self.index[agent]
            if self.mode == "uniform":
                self.direction[i] = self.rng.uniform(-math.pi, math.pi)
            elif not self._inside(P[i], self.direction[i]):
                for _ in range(1000):
                    self.direction[i] = self.rng.uniform(-math.pi, math.pi)
                    if self._inside(P[i], self.direction[i]):
                        break
            out[agent] = self.codec.encode_heading(float(self.direction[i]), float(th[i]))
        return out
