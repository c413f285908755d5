"""Experiment suites built on the env and the controllers, each writing its own sections of
``EXPERIMENTS.md`` and leaving the others as they are (``experiments.report``):
``experiments.thesis`` reruns the thesis's chapter 5 (``python evaluate.py --thesis``),
``experiments.maps`` compares straight-line and geodesic controllers on the example maps
(``python -m experiments.maps``), ``experiments.comm`` limited communication
(``python -m experiments.comm``)."""
