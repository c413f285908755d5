"""Experiment suites built on the env and the controllers: ``experiments.thesis`` reruns the thesis's
chapter 5 (``python evaluate.py --thesis`` writes ``EXPERIMENTS.md``)."""
