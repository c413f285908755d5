"""The command lines: ``train.py`` / ``mrcov-train`` and ``evaluate.py`` / ``mrcov-evaluate``.

Each CLI only parses its options, resolves the scenario once and hands the frozen ``Scenario`` to
the library (``agents.training``, ``mrcov_env.evaluation``, ``experiments.thesis``);
``mrcov_cli.args`` holds the value syntax the two share (``KEY=VALUE``, ``NAME:KEY=VALUE,...``).
"""
