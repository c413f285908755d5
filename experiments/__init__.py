"""Experiment suites built on the env and the controllers: ``experiments.thesis`` reruns the thesis's
chapter 5 (``python evaluate.py --thesis --out docs/thesis --overwrite --report EXPERIMENTS.md``
regenerates the tracked report)."""
