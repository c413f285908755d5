"""The world: pure state and dynamics (no RL vocabulary, no gymnasium import)."""

from mrcov_env.core.view import WorldView
from mrcov_env.core.world import World

__all__ = ["World", "WorldView"]
