"""Fixtures shared by test modules."""

import pytest


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch thread for a module: on a shared 2-core machine small nets gain nothing from
    more, and torch's spinning threads slow everything else (use with ``pytestmark``)."""
    import torch as th

    n = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(n)


@pytest.fixture(scope="session")
def bench_script():
    """Imports a script of ``benchmarks/`` by name (the folder holds scripts run by path, not a
    package), so that tests run each one small and BENCHMARKS.md's commands cannot rot."""
    import importlib
    import sys
    from pathlib import Path

    folder = str(Path(__file__).resolve().parents[1] / "benchmarks")

    def load(name: str):
        sys.path.insert(0, folder)
        try:
            return importlib.import_module(name)
        finally:
            sys.path.pop(0)

    return load
