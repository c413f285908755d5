"""One world stepped by the engine (``core.batch.WorldBatch`` of one), for tests of the world's
mechanics: attribute reads go to the world, ``reset`` / ``step`` to the engine."""

from types import SimpleNamespace

import numpy as np

from mrcov_env.core.batch import WorldBatch


class OneWorld:
    def __init__(self, scenario, pad: int = 0, global_size: int = 32):
        self.batch = WorldBatch(scenario, 1, pad, global_size, parallel=False)
        self.world = self.batch.worlds[0]

    def reset(self, rng: np.random.Generator) -> SimpleNamespace:
        self.batch.reset(np.zeros(1, np.int64), [rng])
        return self.record()

    def step(self, controls) -> SimpleNamespace:
        self.batch.step(np.asarray(controls, np.float64)[None])
        return self.record()

    def record(self) -> SimpleNamespace:
        """The last step's record, world 0's rows (copies)."""
        r = self.batch.record
        fields = ("new_cells", "mines_found", "collisions", "blocked", "distance")
        return SimpleNamespace(
            **{f: getattr(r, f)[0].copy() for f in fields}, min_spacing=float(r.min_spacing[0])
        )

    def __getattr__(self, name):
        return getattr(self.world, name)
