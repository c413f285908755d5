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


def test_the_sensing_suite_pairs_its_conditions_seed_by_seed(tmp_path, monkeypatch):
    from experiments import sensing

    monkeypatch.setattr(sensing, "CONTROLLERS", sensing.CONTROLLERS[:1])
    rows = sensing.run(2, ("office-5",), processes=1, step_limit=3)
    assert [r["condition"] for r in rows] == [c for c, _ in sensing.CONDITIONS]
    assert all(len(r["results"]) == 2 and r["results"][0].steps == 3 for r in rows)
    table, contrasts = sensing.table(rows), sensing.contrasts(rows)
    assert table.count("| office-5 |") == 4 and "(0/2)" in table  # T100 not reached in 3 steps
    assert contrasts.count("| 2 |") == 2  # both contrasts, two pairs each
    report = tmp_path / "EXPERIMENTS.md"
    sensing.replace_section(report, sensing.HEADING, sensing.section(rows, 2, "cmd", "m", 3))
    assert "episodes cut at 3 steps" in report.read_text()
