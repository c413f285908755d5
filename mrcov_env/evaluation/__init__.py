"""Rollouts of any policy through the env API, with the thesis's team metrics.

One module per part: :mod:`~mrcov_env.evaluation.policy` (the ``Policy`` protocol that scripted
controllers and learned agents share), :mod:`~mrcov_env.evaluation.rollout` (:func:`evaluate`,
the one episode loop), :mod:`~mrcov_env.evaluation.metrics` (:class:`EpisodeResult`,
:func:`summarise`, :func:`paired_differences`), :mod:`~mrcov_env.evaluation.tables` (markdown and
CSV) and :mod:`~mrcov_env.evaluation.plots` (figures and videos; imported on its own, it loads
matplotlib only when it draws) and :mod:`~mrcov_env.evaluation.processes` (``Workers``:
episodes as jobs on spawned worker processes). The public names of the first four are here.

Example::

    from mrcov_env.evaluation import evaluate, summarise, to_markdown
    results = evaluate(policy, "thesis-vig4", range(10), overrides={"start_jitter": 5.0})
    print(to_markdown(summarise(results)))
"""

from mrcov_env.evaluation.metrics import (
    COVERAGE_AT,
    COVERAGE_LEVELS,
    METRICS,
    MINES_AT,
    PAIRED_METRICS,
    SEPARATION_STEPS,
    EpisodeResult,
    paired_differences,
    paired_value,
    summarise,
)
from mrcov_env.evaluation.policy import Policy
from mrcov_env.evaluation.rollout import evaluate
from mrcov_env.evaluation.tables import (
    MARKDOWN_COLUMNS,
    format_mean_sd,
    paired_markdown,
    to_csv,
    to_markdown,
)

__all__ = [
    "COVERAGE_AT",
    "COVERAGE_LEVELS",
    "MARKDOWN_COLUMNS",
    "METRICS",
    "MINES_AT",
    "PAIRED_METRICS",
    "SEPARATION_STEPS",
    "EpisodeResult",
    "Policy",
    "evaluate",
    "format_mean_sd",
    "paired_differences",
    "paired_markdown",
    "paired_value",
    "summarise",
    "to_csv",
    "to_markdown",
]
