"""benchmarks/bench_batched.py's --quick run, end to end with VMAS, so that the benchmark of
BENCHMARKS.md's batched table cannot rot (about 5 s)."""


def test_bench_batched_quick_run(bench_script, tmp_path, capsys):
    bench = bench_script("bench_batched")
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
