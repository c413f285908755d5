# BenchMARL task mrcov/office_5: the mrcov preset "office-5",
# five robots in the example office map (mrcov_env/maps).
scenario: office-5
# heading-rate bins for BenchMARL's discrete-action algorithms (QMIX, VDN, IQL); the continuous
# ones (MAPPO, IPPO, MASAC, ...) steer with the continuous heading rate and ignore it
discrete_turns: 5
# Scenario fields set over the preset's (docs/scenarios.md). BenchMARL's MLPs take one vector:
# obs_mode flat at the resolution mrcov's own learner reads (agents.observation.view.LearnerView,
# TrainConfig.view: DEFAULT_POOLS): the 64 m crop in 4 m cells (16 x 16) and the 36 x 36 map in
# 2 x 2 blocks (18 x 18), 4,067 values per robot (at 1 m / 1 block: 37,751)
overrides:
  obs_mode: flat
  obs_local_cell: 4
  obs_global_cell: 2
  # starts jittered by ±5 m per seed, as mrcov's own training and evaluation (evaluate.py)
  start_jitter: 5.0
