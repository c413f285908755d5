"""Train a shared PPO policy on mrcov and compare it with the scripted controllers.

    python train.py                      # the default job (~20 min on 2 cores), prints the table
    python train.py --scenario clustered-5 --total-timesteps 1000000 --out runs/long

Writes under --out: model.zip, results.md/.csv (learned vs scripted on the same seeds),
learning_curve.png/.csv, report.json (throughput, BC loss) and TensorBoard logs (tb/).
"""

import argparse
import dataclasses
import sys
import typing

from agents.training import TrainConfig


def build_parser() -> argparse.ArgumentParser:
    """One option per ``TrainConfig`` field, its help from the field's metadata."""
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        flag = f.metadata.get("flag", "--" + f.name.replace("_", "-"))
        help_text = f"{f.metadata['help']} (default: {f.default})"
        if f.type in (bool, "bool"):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                           help=help_text)  # fmt: skip
        elif hints[f.name] == tuple[str, ...]:
            p.add_argument(
                flag,
                nargs="+",
                default=list(f.default),
                dest=f.name,
                metavar="NAME" if f.name == "baselines" else "KEY=VALUE",
                help=help_text,
            )
        elif f.name == "bc_from":
            p.add_argument(flag, default=f.default, metavar="NAME", help=help_text)
        else:
            p.add_argument(flag, type=hints[f.name], default=f.default, help=help_text)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = vars(parser.parse_args(argv))
    if args["bc_from"] in ("none", ""):
        args["bc_from"] = None
    args["baselines"] = tuple(args["baselines"])
    args["scenario_set"] = tuple(args["scenario_set"])
    config = TrainConfig(**args)
    try:
        config.validate()
    except (ValueError, TypeError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    from agents.training import train

    result = train(config)
    t = result["throughput"]
    print(f"\nPPO: {t['samples_per_s']:.0f} samples/s ({t['env_steps_per_s']:.0f} env steps/s), "
          f"{100 * t['env_share']:.0f} % of the time in the env")  # fmt: skip
    print(f"wrote {result['out']}/ (model.zip, results.md, learning_curve.png)\n")
    print(result["table"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
