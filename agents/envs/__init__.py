"""Env adapters: the engine's K worlds as SB3 slots (``slots``), as one in-process ``VecEnv``
(``batched_vec_env``) or over worker processes (``vec_env``, ``_worker``), as a TorchRL env
(``torchrl_env``); the centralised critic's key (``critic_obs``) and the direction-vector action
(``heading_vector``). Imports no other room of ``agents``."""
