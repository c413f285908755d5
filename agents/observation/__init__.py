"""The learner's view of the observation: ``LearnerView`` (``view``: resolutions, frontier and
mine keys, critic key, heading vector; saved with each checkpoint), the pooling that checkpoints
trained before views read through (``obs_pool``) and the frontier keys' old home
(``frontier_features``). Imports ``agents.envs`` only."""
