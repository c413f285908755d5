"""Adapters of ``mrcov_v0`` to other APIs, above the env they wrap.

:mod:`~mrcov_env.wrappers.centralised`: :class:`CentralisedCoverageEnv`, the whole team as one
Gymnasium agent (registered as ``mrcov/Coverage-v0`` when it is imported, as ``import mrcov_env``
does).
"""

from mrcov_env.wrappers.centralised import CentralisedCoverageEnv, env_factory

__all__ = ["CentralisedCoverageEnv", "env_factory"]
