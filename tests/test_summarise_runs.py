"""benchmarks/summarise_runs.py: the goal and PPO-improves columns from runs' files."""

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "summarise_runs.py"
spec = importlib.util.spec_from_file_location("summarise_runs", SCRIPT)
summarise_runs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(summarise_runs)


RESULTS = ("policy,scenario,seeds,coverage_200_mean,T90_mean,T90_n\n"
           "learned,thesis-multi5[start_jitter=5.0],20,0.99,131.5,20\n"
           "vig (teacher),thesis-multi5[start_jitter=5.0],20,0.98,,0\n")


def _point(step, cov, t90=130.0):
    return {"timesteps": step, "coverage_200": cov, "coverage_200_se": 0.001, "T90": t90,
            "mines_100": 110.0}  # fmt: skip


@pytest.mark.parametrize(
    ("covs", "verdict"),
    [
        ((0.995, 0.996, 0.997), "yes"),
        ((0.995, 0.994, 0.994), "no"),  # never 1 point below, but the final is below the start
        ((0.995, 0.980, 0.998), "no"),  # 1.5 points below on the way
        ((0.995, 0.986, 0.996), "yes"),  # 0.9 below on the way: within the 1 point allowed
    ],
)
def test_ppo_improves_needs_every_point_within_1_point_and_the_final_above(covs, verdict):
    curve = [_point(i * 1000, c) for i, c in enumerate(covs)]
    assert summarise_runs.ppo_improves(curve).startswith(verdict + ":")


def test_the_tables_read_each_run_folder(tmp_path, capsys):
    run = tmp_path / "seed0"
    run.mkdir()
    curve = [_point(0, 0.995, 128.6), _point(51200, 0.998, None)]
    report = {"config": {"seed": 0, "curve_episodes": 20}, "curve": curve,
              "selected": curve[0], "dagger": {"rounds": [{"seconds": 10.0}]},
              "throughput": {"learn_seconds": 100.0, "samples_per_s": 1200.0}}  # fmt: skip
    (run / "report.json").write_text(json.dumps(report))
    (run / "results.csv").write_text(RESULTS)
    (run / "paired.csv").write_text(
        "against,scenario,pairs,coverage_200_diff,coverage_200_se,T90_diff,T90_se,mines_100_diff,"
        "mines_100_se\ndiscoverage,thesis-multi5[start_jitter=5.0],20,0.5,0.4,-5.4,4.4,5.1,2.3\n"
        "vig,thesis-multi5[start_jitter=5.0],20,-3.0,1.0,2.0,1.0,0.0,1.0\n"  # points, as train.py
    )
    summarise_runs.main([str(run)])
    out = capsys.readouterr().out
    assert ("| seed0 | 0 | thesis-multi5 | discoverage | 20 | +0.5 ± 0.4 | -5.4 ± 4.4 | "
            "+5.1 ± 2.3 | met |") in out
    assert "| seed0 | 0 | thesis-multi5 | vig | 20 |" in out and "| met |" not in out.split("vig")[1].split("\n")[0]
    assert "128.6 → –" in out and "yes: lowest point +0.30, final +0.30" in out


def test_the_more_mines_goal_needs_two_standard_errors_against_each_controller(tmp_path, capsys):
    run = tmp_path / "clustered"
    run.mkdir()
    curve = [_point(0, 0.98), _point(1000, 0.99)]
    report = {"config": {"seed": 1, "curve_episodes": 40}, "curve": curve, "selected": curve[1],
              "throughput": {"learn_seconds": 1.0, "samples_per_s": 1.0}}  # fmt: skip
    (run / "report.json").write_text(json.dumps(report))
    (run / "results.csv").write_text(RESULTS)
    (run / "paired.csv").write_text(
        "against,scenario,pairs,coverage_200_diff,coverage_200_se,T90_diff,T90_se,mines_100_diff,"
        "mines_100_se\ndiscoverage,c,40,0.0,0.3,10.0,3.0,9.0,3.9\nvig,c,40,0.8,0.4,-6.7,2.8,7.2,3.8\n"
        "random,c,40,20.0,1.0,-150.0,9.0,50.0,6.0\n"
    )
    summarise_runs.main([str(run), "--against", "discoverage", "vig", "--goal", "more-mines"])
    rows = {line.split(" | ")[3]: line for line in capsys.readouterr().out.splitlines()
            if line.startswith("| clustered | 1 |")}  # fmt: skip
    assert rows["discoverage"].endswith("| met |")  # 9.0 > 2 x 3.9
    assert rows["vig"].endswith("| missed |")  # 7.2 < 2 x 3.8
    assert rows["random"].endswith("|  |")  # not one of --against


def test_a_mixture_s_rows_name_their_part_and_can_be_kept_to_the_teachers(tmp_path, capsys):
    run = tmp_path / "mix"
    run.mkdir()
    curve = [_point(0, 0.9), _point(1000, 0.91)]
    report = {"config": {"seed": 2, "curve_episodes": 20}, "curve": curve, "selected": curve[1],
              "throughput": {"learn_seconds": 1.0, "samples_per_s": 1.0}}  # fmt: skip
    (run / "report.json").write_text(json.dumps(report))
    (run / "results.csv").write_text(RESULTS)
    (run / "paired.csv").write_text(
        "against,scenario,pairs,coverage_200_diff,coverage_200_se,T90_diff,T90_se,mines_100_diff,"
        "mines_100_se\nlawnmower (teacher),\"rooms-5[start_jitter=5.0,line_of_sight=True]\",20,"
        "-1.5,0.5,3,2,0,1\nrandom,\"rooms-5[start_jitter=5.0,line_of_sight=True]\",20,5,1,-9,2,1,1\n"
        "vig,rooms-5[start_jitter=5.0],20,,,,,,\n"  # nothing paired: dashes, never "met"
    )
    summarise_runs.main([str(run), "--against", "teacher", "vig", "--only-against"])
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| mix | 2 |")]
    assert rows[0].startswith("| mix | 2 | rooms-5 (line_of_sight=True) | lawnmower (teacher) |")
    assert rows[0].endswith("| missed |")  # 1.5 points below, 2 SE = 1.0: not within
    assert rows[1] == "| mix | 2 | rooms-5 | vig | 20 | – | – | – | missed |" and len(rows) == 2


def test_the_parts_table_puts_each_run_s_learned_policy_beside_its_teacher(tmp_path, capsys):
    runs = []
    for name in ("a", "b"):
        run = tmp_path / name
        run.mkdir()
        (run / "results.csv").write_text(RESULTS)
        runs.append(run)
    table = summarise_runs.parts_table(runs).splitlines()
    assert table[0] == "| scenario | a | b |"
    assert table[2] == ("| thesis-multi5 | 99.0 % / 132 (20/20) vs 98.0 % / – (0/20) | "
                        "99.0 % / 132 (20/20) vs 98.0 % / – (0/20) |")  # fmt: skip
