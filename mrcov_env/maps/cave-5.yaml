# made by mrcov_env/maps/make_examples.py (seed 3)
image: cave-5.png
resolution: 0.5
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
