"""The algorithm: extractors (``features``), PPO with a centralised critic (``ppo``), behaviour
cloning and DAgger (``imitation``, ``dagger``), team-metric callbacks, safe checkpoints (writing:
``checkpoint_format``; loading: ``checkpoint``), ``load_policy`` (``policy``), jobs on worker
processes (``workers``) and the whole training run (``training``). Imports ``agents.envs`` and ``agents.observation``."""
