"""Train a shared policy on mrcov and compare it with the scripted controllers.

    python train.py                      # the default job (a mixture of worlds), prints the tables
    python train.py --scenario thesis-multi5   # one scenario
    python train.py --scenario clustered-5 --total-timesteps 1000000 --out runs/long
    python train.py --scenario my_map.toml --set n_robots=8 --set width=200
    python train.py --scenario my_mixture.toml  # [[part]] tables: agents/learning/worlds.py

By default one policy trains on a mixture of worlds (agents.learning.worlds.DEFAULT_MIXTURE):
teams of 3, 5 and 10 robots on the open field, obstacles, a 75 m radio, and generated floor plans,
caves and fields seen with line of sight, each part with its own teacher. The pipeline: DAgger from a
scripted teacher (demonstrations, then rounds in which the learner
drives more and more while the teacher labels every state it visits), then PPO with a centralised
critic and an imitation term that fades out, then one table of the learned policy against the
scripted controllers on the same seeds, a row group per scenario of the mixture, with paired
differences and their standard errors.

Writes into one run folder (--out; by default a fresh
runs/<scenario>__<exp_name>__<seed>__<unix time>, cleanrl's naming; a folder that holds a previous
run is refused unless --overwrite): model.zip (the learning curve's best policy by --select-by, T90
by default, the post-DAgger one included), last_model.zip (PPO's last), results.md/.csv (learned vs
scripted), paired.csv (learned minus each controller, per metric), learning_curve.png/.csv
(coverage after 200 steps with its standard error over the curve's own seeds), report.json (DAgger
rounds, throughput, curve) and TensorBoard logs (tb/). The closing line names the run folder and
every file written.
"""

import argparse
import dataclasses
import sys
import typing

from agents.learning.training import LIMITS, TrainConfig
from mrcov_cli import run_folder
from mrcov_cli.args import OneLineParser, error_line, parse_assignment

KEY_VALUE_FIELDS = ("overrides", "teacher_param")  # repeatable KEY=VALUE, parsed into dicts here


def build_parser() -> argparse.ArgumentParser:
    """One option per ``TrainConfig`` field, its help from the field's metadata (and its range,
    ``agents.learning.training.LIMITS``)."""
    p = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        flags = f.metadata.get("flags", ("--" + f.name.replace("_", "-"),))
        shown = f.default not in (None, dataclasses.MISSING)
        help_text = f.metadata["help"] + _range(f.name)
        help_text += f" (default: {f.default})" if shown else ""
        if hints[f.name] in (bool, bool | None):
            p.add_argument(*flags, action=argparse.BooleanOptionalAction, default=f.default,
                           help=help_text)  # fmt: skip
        elif hints[f.name] == tuple[str, ...]:
            p.add_argument(*flags, nargs="+", default=list(f.default), dest=f.name,
                           metavar="NAME", help=help_text)  # fmt: skip
        elif f.name in KEY_VALUE_FIELDS:  # --set a=1 --set b=2: both count
            p.add_argument(*flags, nargs="+", action="extend", default=[], dest=f.name,
                           metavar="KEY=VALUE", help=help_text)  # fmt: skip
        elif f.name in ("scenario", "teacher", "out"):  # strings (TrainConfig takes more)
            metavar = {"scenario": "NAME_OR_TOML", "teacher": "NAME", "out": "DIR"}[f.name]
            p.add_argument(*flags, default=f.default, dest=f.name, metavar=metavar,
                           help=help_text)  # fmt: skip
        else:  # an optional count (n_envs) is given as an int on the command line
            kind = int if hints[f.name] == int | None else hints[f.name]
            p.add_argument(*flags, type=kind, default=f.default, dest=f.name,
                           choices=f.metadata.get("choices"), help=help_text)  # fmt: skip
    return p


def _range(name: str) -> str:
    if name not in LIMITS:
        return ""
    lo, hi = LIMITS[name]
    if isinstance(lo, int):
        return f"; an integer in [{lo:_}, {hi:_}]"
    return f"; a number in ({lo:g}, {hi:g}]"


def main(argv=None) -> int:
    """Parse the command line, resolve and check the scenario, every option (its range, the seeds,
    the memory the run needs) and that --out can be written, once: bad input exits with status 2
    and one line, before any folder is made. Then train on those scenarios; an error there keeps
    its traceback."""
    parser = build_parser()
    args = vars(parser.parse_args(argv))
    args["baselines"] = tuple(args["baselines"])
    try:
        for name in KEY_VALUE_FIELDS:
            args[name] = dict(parse_assignment(a) for a in args[name])
        config = TrainConfig(**args)
        # the default run folder is made inside runs/; --out as run_folder.normalise reads it
        out = run_folder.check_writable(config.out if config.out is not None else "runs")
        if config.out is not None:
            config.out = str(out)
        parts = config.validate()
        if config.out is None:  # its name too (the scenario's and exp_name's lengths)
            run_folder.check_writable(config.fresh_run_folder(), "the run folder")
    except (ValueError, TypeError, OSError) as exc:
        parser.exit(2, f"{parser.prog}: error: {error_line(exc)}\n")
    from agents.learning.training import train

    result = train(config, parts)
    t = result["throughput"]
    print(f"\nPPO: {t['samples_per_s']:.0f} samples/s ({t['env_steps_per_s']:.0f} env steps/s), "
          f"{100 * t['env_share']:.0f} % of the time in the env")  # fmt: skip
    print(f"\n{result['table']}\n{result['paired_table']}")
    print(f"run folder {result['out']}: wrote " + ", ".join(result["files"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
