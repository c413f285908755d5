"""Adapters of ``mrcov_v0`` to other APIs, above the env they wrap.

:mod:`~mrcov_env.wrappers.centralised`: :class:`CentralisedCoverageEnv`, the whole team as one
Gymnasium agent (registered as ``mrcov/Coverage-v0`` when it is imported, as ``import mrcov_env``
does); :mod:`~mrcov_env.wrappers.vector`: :class:`CoverageVectorEnv`, K of those as one Gymnasium
``VectorEnv`` over the batched env (``mrcov/Coverage-v0``'s ``vector_entry_point``).
"""

from mrcov_env.wrappers.centralised import CentralisedCoverageEnv, env_factory
from mrcov_env.wrappers.vector import CoverageVectorEnv

__all__ = ["CentralisedCoverageEnv", "CoverageVectorEnv", "env_factory"]
