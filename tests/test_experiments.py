"""The experiment suites' reports: rerunning one replaces only its own sections of a shared report
(EXPERIMENTS.md holds the thesis suite's, experiments.maps' and hand-written ones)."""

from experiments import thesis


def test_thesis_report_keeps_sections_it_does_not_write(tmp_path):
    report = tmp_path / "EXPERIMENTS.md"
    ours = thesis.EXPERIMENTS[0].title
    report.write_text(
        f"# old header\n\n## {ours}\n\nstale thesis table\n\n## By hand\n\nkeep me\n\n"
        "## Obstacle-aware controllers\n\nmaps table\n",
        encoding="utf-8",
    )
    thesis.write_report({}, tmp_path / "figures", report, "python evaluate.py --thesis", [0, 1])
    text = report.read_text(encoding="utf-8")
    assert "stale thesis table" not in text and "old header" not in text
    assert text.startswith("# The thesis's experiments, reproduced")
    assert text.index("## By hand\n\nkeep me") < text.index("## Obstacle-aware controllers")
    assert text.endswith("maps table\n")
