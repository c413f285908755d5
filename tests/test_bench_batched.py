"""benchmarks/bench_batched.py's --quick run, end to end with VMAS, so that the benchmark of
BENCHMARKS.md's batched table cannot rot (about 5 s)."""

import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_bench_batched_quick_run(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        bench = importlib.import_module("bench_batched")
    finally:
        sys.path.pop(0)
    out = tmp_path / "batched.md"
    text = bench.main(["--quick", "--out", str(out)])
    assert out.read_text() == text and text in capsys.readouterr().out
    for row in (
        "| VMAS discovery (CPU) | 5 | 4 |",
        "| mrcov BatchedEnv swarm-20 | 20 | 4 |",
        "| mrcov thesis-multi5, Python loop over envs | 5 | 2 |",
        "| thesis-multi5 compact 16/12 | 5 | 4 |",
        "| mrcov BatchedEnv thesis-multi5 | 4 |",
    ):
        assert row in text
    ratios = [line for line in text.splitlines() if line.startswith("| 20 | 4 |")]
    assert len(ratios) == 1 and ratios[0].endswith("x |")  # VMAS and mrcov both measured
    assert "n/a" not in text and "| 2,828 |" in text  # compact observation: 2,828 bytes per robot
