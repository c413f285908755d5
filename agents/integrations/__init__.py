"""mrcov under other libraries' trainers, one module per library, each importing its library (so
nothing is imported here); docs/integrations.md has the recipes and the versions tested.

* ``agents.integrations.benchmarl`` -- the scenario families as BenchMARL tasks on the batched env
  (extra ``benchmarl``);
* ``agents.integrations.rllib`` -- RLlib: the env registered and a shared-policy ``PPOConfig`` in
  one call (extra ``rllib``).
"""
