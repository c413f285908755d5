"""Registration of ``mrcov_v0`` in PettingZoo's registry (PettingZoo >= 1.27 has one).

After ``import mrcov_env``: ``pettingzoo.make("parallel", "mrcov/mrcov-v0", n_robots=10)`` and
``pettingzoo.make("aec", "mrcov/mrcov-v0")``.
"""

ENV_ID = "mrcov/mrcov-v0"


def register_pettingzoo() -> bool:
    """Register the AEC and parallel entry points once; False where PettingZoo has no registry."""
    try:
        from pettingzoo.env_registry.registration import aec_registry, parallel_registry, register
    except ImportError:  # PettingZoo 1.26 has no registry
        return False
    if ENV_ID not in parallel_registry:
        register("parallel", ENV_ID, entry_point="mrcov_env.mrcov_v0:parallel_env")
    if ENV_ID not in aec_registry:
        register("aec", ENV_ID, entry_point="mrcov_env.mrcov_v0:env")
    return True
