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
