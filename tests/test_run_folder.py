import os

import pytest

from i3dslam.errors import DataError
from i3dslam.run_folder import INCOMPLETE_MARKER, output_file, run_folder


def _old_run(out):
    out.mkdir()
    (out / "result.txt").write_text("old")


def test_completed_run_replaces_the_folder_only_at_the_end(tmp_path):
    out = tmp_path / "run"
    _old_run(out)
    with run_folder(out, overwrite=True) as tmp:
        assert tmp != out and tmp.parent == out.parent
        (tmp / "new.txt").write_text("new")
        assert (out / "result.txt").read_text() == "old"  # untouched while running
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # nothing left beside


def test_existing_results_are_refused_before_any_work(tmp_path):
    out = tmp_path / "run"
    _old_run(out)
    with pytest.raises(DataError, match="--overwrite"):
        with run_folder(out):
            raise AssertionError("the block must not run")
    (tmp_path / "empty").mkdir()
    with run_folder(tmp_path / "empty") as tmp:  # an empty folder is no earlier run
        (tmp / "a").write_text("a")
    assert (tmp_path / "empty" / "a").is_file()


def test_output_that_is_a_file_or_under_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(DataError, match="is a file"):
        with run_folder(tmp_path / "f"):
            pass
    with pytest.raises(DataError, match="is a file, not a folder"):
        with run_folder(tmp_path / "f" / "run"):
            pass
    with pytest.raises(DataError, match="is a folder"):
        with output_file(tmp_path):
            pass


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_unwritable_parent_is_refused(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    with pytest.raises(DataError, match="cannot be written"):
        with run_folder(locked / "run"):
            pass


def test_interrupted_run_keeps_old_results_and_marks_the_partial_one(tmp_path):
    out = tmp_path / "run"
    _old_run(out)
    with pytest.raises(KeyboardInterrupt):
        with run_folder(out, overwrite=True) as tmp:
            (tmp / "vo.tum").write_text("0 0 0 0 0 0 0 1\n")
            raise KeyboardInterrupt
    assert sorted(p.name for p in out.iterdir()) == ["result.txt"]
    partial = tmp_path / "run.incomplete"
    assert (partial / "vo.tum").is_file()
    assert "interrupted" in (partial / INCOMPLETE_MARKER).read_text()


def test_failed_run_on_bad_input_leaves_nothing_new(tmp_path):
    out = tmp_path / "run"
    _old_run(out)
    with pytest.raises(DataError):
        with run_folder(out, overwrite=True) as tmp:
            (tmp / "config.yaml").write_text("a: 1\n")
            raise DataError("bad input")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert (out / "result.txt").read_text() == "old"


def test_output_file_is_replaced_atomically(tmp_path):
    out = tmp_path / "sub" / "fused.tum"
    with output_file(out) as tmp:
        assert tmp.suffix == ".tum"
        tmp.write_text("one\n")
    assert out.read_text() == "one\n"
    with pytest.raises(RuntimeError):
        with output_file(out) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert out.read_text() == "one\n"
    assert sorted(p.name for p in out.parent.iterdir()) == ["fused.tum"]
