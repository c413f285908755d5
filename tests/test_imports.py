"""The library's layers: ``import mrcov_env`` and ``import mrcov_env.evaluation`` load no plotting or
learning library (matplotlib, torch, stable-baselines3), which only figures and ``agents`` need."""

import subprocess
import sys

import pytest

HEAVY = ("matplotlib", "torch", "stable_baselines3")


@pytest.mark.parametrize("module", ["mrcov_env", "mrcov_env.evaluation", "mrcov_env.wrappers"])
def test_import_loads_no_plotting_or_learning_library(module):
    code = (
        f"import sys, {module}\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]", f"import {module} loaded {out.strip()}"
