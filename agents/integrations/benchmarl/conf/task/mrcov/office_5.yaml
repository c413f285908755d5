# BenchMARL task mrcov/office_5: the mrcov preset "office-5",
# five robots in the example office map (mrcov_env/maps).
scenario: office-5
# heading-rate bins for BenchMARL's discrete-action algorithms (QMIX, VDN, IQL); the continuous
# ones (MAPPO, IPPO, MASAC, ...) steer with the continuous heading rate and ignore it
discrete_turns: 5
# Scenario fields set over the preset's (docs/scenarios.md). BenchMARL's MLPs take one vector:
# obs_mode flat, the 64 m crop in 4 m cells and the map in 3-block cells, 2,807 values per robot
overrides:
  obs_mode: flat
  obs_local_cell: 4
  obs_global_cell: 3
