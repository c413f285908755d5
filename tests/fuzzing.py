"""Shared hypothesis settings and strategies of the fuzz tests (test_fuzz_scenarios.py,
test_fuzz_actions.py). ``MRCOV_FUZZ_EXAMPLES`` sets the number of examples (80 by default)."""

import math
import os

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

FUZZ_EXAMPLES = int(os.environ.get("MRCOV_FUZZ_EXAMPLES", "80"))
FUZZ = settings(
    max_examples=FUZZ_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

_OBJ = object()
# Wrong types, non-finite, signs and extremes. Valid map and crop sizes stay small so that a
# rollout takes milliseconds (Scenario bounds them:
# test_fuzz_scenarios.test_bad_scenarios_rejected).
BAD = st.sampled_from(
    [None, "", "abc", b"x", [], {}, (), _OBJ, True, False, 1j, [1, 2], (1.0, 2.0, 3.0)]
    + [math.nan, math.inf, -math.inf, -1, 0, -1e300, 1e300, 1e-300, 5e-324, 10**30, -(10**30)]
    + [0.5, -0.5, np.float32(2.0), np.int64(3), np.nan]
)
