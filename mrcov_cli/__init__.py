"""The command lines: ``train.py`` / ``mrcov-train`` and ``evaluate.py`` / ``mrcov-evaluate``.

Each CLI only parses its options, resolves the scenario once and hands the frozen ``Scenario`` to
the library (``agents.learning.training``, ``mrcov_env.evaluation``, ``experiments.thesis``);
``mrcov_cli.args`` holds the value syntax the two share (``KEY=VALUE``, ``NAME:KEY=VALUE,...``),
``mrcov_cli.run_folder`` their output folder (fresh by default, an unwritable one refused early).
"""
