"""The run folder shared by evaluate.py and train.py (mrcov_cli.run_folder): fresh names, and an
--out that cannot be written refused before any work, with one line and exit status 2."""

from __future__ import annotations

import pytest

from mrcov_cli import run_folder


def test_fresh_names_follow_cleanrl():
    path = run_folder.fresh("eval", "thesis-multi5")
    assert path.parent.name == "runs"
    *parts, stamp = path.name.split("__")
    assert parts == ["eval", "thesis-multi5"] and stamp.isdigit()


def test_check_writable_accepts_new_and_existing_folders(tmp_path):
    assert run_folder.check_writable(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert run_folder.check_writable(tmp_path) == tmp_path
    assert list(tmp_path.iterdir()) == []  # the probe leaves nothing behind


@pytest.mark.parametrize(
    ("out", "message"),
    [("", "--out is empty"), ("{file}", "is a file, not a folder"), ("{file}/sub", "on the way"),
     ("/proc/mrcov-out", "cannot be written"), ("/sys/mrcov-out/x", "cannot be written")],
)  # fmt: skip
def test_check_writable_refuses_with_one_line(tmp_path, out, message):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match=message) as exc:
        run_folder.check_writable(out.format(file=tmp_path / "f"))
    assert "\n" not in str(exc.value)


def test_check_new_refuses_a_non_empty_folder(tmp_path):
    run_folder.check_new(tmp_path, overwrite=False)  # empty: fine
    (tmp_path / "old.png").write_bytes(b"")
    with pytest.raises(ValueError, match="--overwrite"):
        run_folder.check_new(tmp_path, overwrite=False)
    assert run_folder.check_new(tmp_path, overwrite=True) == tmp_path


def test_train_cli_unwritable_out_exits_2_before_any_work(tmp_path, monkeypatch, capsys):
    import agents.learning.training
    from mrcov_cli import train

    def no_training(*args, **kwargs):
        raise AssertionError("training started before --out was checked")

    monkeypatch.setattr(agents.learning.training, "train", no_training)
    (tmp_path / "f").write_text("x")
    for out, message in (("", "empty"), (str(tmp_path / "f"), "is a file"),
                         (str(tmp_path / "f" / "run"), "on the way"),
                         ("/proc/mrcov-run", "cannot be written")):  # fmt: skip
        with pytest.raises(SystemExit) as exc:
            train.main(["--out", out])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and message in err and len(err.strip().splitlines()) == 1
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").write_text("a file where the default run folder's parent goes")
    with pytest.raises(SystemExit) as exc:
        train.main([])
    assert exc.value.code == 2 and "'runs' is a file" in capsys.readouterr().err
