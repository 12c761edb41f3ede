"""Behaviour of RunFolder: all-or-nothing publication, no overwrites, clear parent errors."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from canopies_drake import run_folder
from canopies_drake.run_folder import RunFolder, RunFolderError


class Boom(Exception):
    pass


def entries(parent: Path) -> list[str]:
    return sorted(os.listdir(parent))


def test_success_publishes_all_files_under_final_name(tmp_path):
    with RunFolder.create(tmp_path, name="run1") as run:
        assert run.final_path == tmp_path / "run1"
        assert run.path.parent == tmp_path
        assert run.path.name.startswith(".run1.partial-")
        assert run.path.is_dir()
        assert not run.final_path.exists()
        run.write_text("scenario.yaml", "scenario: home_pose\n")
        run.write_bytes("recording.html", b"<html></html>")
        run.write_json("summary.json", {"ok": True})
        run.append_jsonl("events.jsonl", {"t": 0.0})
        run.write_npz("timeseries.npz", t=np.arange(3.0))
        run.path_for("plots/q.txt").write_text("q", encoding="utf-8")

    final = tmp_path / "run1"
    assert entries(tmp_path) == ["run1"]
    assert run.path == final
    assert sorted(p.relative_to(final).as_posix() for p in final.rglob("*") if p.is_file()) == [
        "events.jsonl",
        "plots/q.txt",
        "recording.html",
        "scenario.yaml",
        "summary.json",
        "timeseries.npz",
    ]
    assert (final / "scenario.yaml").read_text(encoding="utf-8") == "scenario: home_pose\n"
    assert (final / "recording.html").read_bytes() == b"<html></html>"


def test_exception_leaves_nothing_and_propagates(tmp_path):
    with pytest.raises(Boom, match="mid-run"):
        with RunFolder.create(tmp_path, name="run1") as run:
            run.write_text("scenario.yaml", "x")
            run.write_npz("timeseries.npz", q=np.zeros((2, 2)))
            raise Boom("mid-run")
    assert entries(tmp_path) == []


def test_keyboard_interrupt_also_removes_work_dir(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with RunFolder.create(tmp_path) as run:
            run.write_text("a.txt", "x")
            raise KeyboardInterrupt
    assert entries(tmp_path) == []


def test_failed_cleanup_is_noted_on_the_original_exception(tmp_path, monkeypatch):
    def refuse(path, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(path))

    with pytest.raises(Boom) as excinfo:
        with RunFolder.create(tmp_path, name="run1") as run:
            monkeypatch.setattr(run_folder.shutil, "rmtree", refuse)
            raise Boom
    assert any(str(run.path) in note for note in excinfo.value.__notes__)


def test_existing_explicit_name_raises_and_is_untouched(tmp_path):
    existing = tmp_path / "run1"
    existing.mkdir()
    (existing / "summary.json").write_text("old", encoding="utf-8")

    with pytest.raises(RunFolderError, match=re.escape(str(existing))):
        RunFolder.create(tmp_path, name="run1")

    assert entries(tmp_path) == ["run1"]
    assert entries(existing) == ["summary.json"]
    assert (existing / "summary.json").read_text(encoding="utf-8") == "old"


def test_run_folder_error_is_an_os_error():
    assert issubclass(RunFolderError, OSError)


def test_explicit_name_taken_during_run_raises_and_discards_work(tmp_path):
    with pytest.raises(RunFolderError, match=re.escape(str(tmp_path / "run1"))):
        with RunFolder.create(tmp_path, name="run1") as run:
            run.write_text("mine.txt", "mine")
            (tmp_path / "run1").mkdir()
            (tmp_path / "run1" / "theirs.txt").write_text("theirs", encoding="utf-8")
    assert entries(tmp_path) == ["run1"]
    assert entries(tmp_path / "run1") == ["theirs.txt"]


def test_empty_dir_appearing_at_final_name_is_not_replaced(tmp_path):
    # os.rename would silently replace an empty directory; the publish step must not.
    with pytest.raises(RunFolderError, match=re.escape(str(tmp_path / "run1"))):
        with RunFolder.create(tmp_path, name="run1") as run:
            run.write_text("mine.txt", "mine")
            (tmp_path / "run1").mkdir()
    assert entries(tmp_path) == ["run1"]
    assert entries(tmp_path / "run1") == []


def test_default_name_is_a_timestamp(tmp_path):
    with RunFolder.create(tmp_path) as run:
        pass
    assert re.fullmatch(r"\d{8}-\d{6}", run.final_path.name)
    assert entries(tmp_path) == [run.final_path.name]


def test_default_names_are_unique_within_one_second(tmp_path, monkeypatch):
    monkeypatch.setattr(run_folder, "_timestamp", lambda: "20250101-120000")
    with RunFolder.create(tmp_path) as first:
        first.write_text("n.txt", "1")
    with RunFolder.create(tmp_path) as second:
        second.write_text("n.txt", "2")
    # Two runs open at the same time must not pick the same name either.
    with RunFolder.create(tmp_path) as third, RunFolder.create(tmp_path) as fourth:
        third.write_text("n.txt", "3")
        fourth.write_text("n.txt", "4")

    names = [r.final_path.name for r in (first, second, third, fourth)]
    assert names == [
        "20250101-120000",
        "20250101-120000-2",
        "20250101-120000-3",
        "20250101-120000-4",
    ]
    assert entries(tmp_path) == sorted(names)
    for i, name in enumerate(names, start=1):
        assert (tmp_path / name / "n.txt").read_text(encoding="utf-8") == str(i)


def test_default_name_taken_during_run_moves_to_next_suffix(tmp_path, monkeypatch):
    monkeypatch.setattr(run_folder, "_timestamp", lambda: "20250101-120000")
    with RunFolder.create(tmp_path) as run:
        run.write_text("mine.txt", "mine")
        (tmp_path / "20250101-120000").mkdir()
        (tmp_path / "20250101-120000" / "theirs.txt").write_text("theirs", encoding="utf-8")
    assert run.final_path == tmp_path / "20250101-120000-2"
    assert entries(run.final_path) == ["mine.txt"]
    assert entries(tmp_path / "20250101-120000") == ["theirs.txt"]


def test_missing_parent_is_created(tmp_path):
    parent = tmp_path / "a" / "b"
    with RunFolder.create(parent, name="run1") as run:
        run.write_text("x.txt", "x")
    assert (parent / "run1" / "x.txt").is_file()


def test_parent_under_a_regular_file_raises_naming_it(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a dir", encoding="utf-8")
    parent = blocker / "runs"
    with pytest.raises(RunFolderError, match=re.escape(str(parent))) as excinfo:
        RunFolder.create(parent)
    assert str(blocker) in str(excinfo.value)
    assert entries(tmp_path) == ["file"]


def test_parent_that_is_a_file_raises_naming_it(tmp_path):
    parent = tmp_path / "runs"
    parent.write_text("not a dir", encoding="utf-8")
    with pytest.raises(RunFolderError, match=re.escape(str(parent))):
        RunFolder.create(parent, name="run1")
    assert entries(tmp_path) == ["runs"]


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0,
    reason="root ignores directory permissions",
)
def test_unwritable_parent_raises_naming_it(tmp_path):
    parent = tmp_path / "runs"
    parent.mkdir(mode=0o500)
    try:
        with pytest.raises(RunFolderError, match=re.escape(str(parent))):
            RunFolder.create(parent)
        assert entries(parent) == []
    finally:
        parent.chmod(0o700)


@pytest.mark.parametrize("relname", ["/etc/x", "../x", "a/../../x", "a/..", "", "."])
def test_relname_escaping_the_folder_is_rejected(tmp_path, relname):
    parent = tmp_path / "runs"
    with RunFolder.create(parent, name="run1") as run:
        with pytest.raises(ValueError, match="relative path inside the run folder"):
            run.write_text(relname, "x")
        with pytest.raises(ValueError):
            run.path_for(relname)
    assert entries(tmp_path) == ["runs"]
    assert entries(parent / "run1") == []


@pytest.mark.parametrize("name", ["", ".", "..", ".hidden", "a/b", "a/"])
def test_invalid_explicit_name_is_rejected(tmp_path, name):
    with pytest.raises(ValueError, match="single non-hidden path component"):
        RunFolder.create(tmp_path, name=name)
    assert entries(tmp_path) == []


def test_json_converts_numpy_values(tmp_path):
    summary = {
        "steps": np.int64(7),
        "rms": np.float32(0.5),
        "ok": np.bool_(True),
        "q": np.arange(6, dtype=np.float64).reshape(2, 3),
        "ids": np.array([1, 2], dtype=np.int32),
        "nested": [{"b": np.uint8(3)}],
    }
    with RunFolder.create(tmp_path, name="run1") as run:
        run.write_json("summary.json", summary)
    text = (tmp_path / "run1" / "summary.json").read_text(encoding="utf-8")
    assert json.loads(text) == {
        "steps": 7,
        "rms": 0.5,
        "ok": True,
        "q": [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]],
        "ids": [1, 2],
        "nested": [{"b": 3}],
    }
    assert text.endswith("}\n")
    assert '\n  "ids": [' in text  # indent=2
    keys = [line.split('"')[1] for line in text.splitlines() if line.startswith('  "')]
    assert keys == sorted(keys)


def test_json_rejects_unserializable_objects(tmp_path):
    with pytest.raises(TypeError, match="object"):
        with RunFolder.create(tmp_path, name="run1") as run:
            run.write_json("summary.json", {"x": object()})
    assert entries(tmp_path) == []


def test_append_jsonl_writes_one_object_per_line(tmp_path):
    with RunFolder.create(tmp_path, name="run1") as run:
        run.append_jsonl("events.jsonl", {"t": np.float64(0.1), "event": "grasp"})
        run.append_jsonl("events.jsonl", {"t": 0.2, "q": np.zeros(2)})
    lines = (tmp_path / "run1" / "events.jsonl").read_text(encoding="utf-8").splitlines()
    assert [json.loads(line) for line in lines] == [
        {"event": "grasp", "t": 0.1},
        {"q": [0.0, 0.0], "t": 0.2},
    ]


def test_npz_roundtrip_keeps_exact_name(tmp_path):
    t = np.linspace(0.0, 1.0, 11)
    q = np.random.default_rng(0).normal(size=(11, 7))
    with RunFolder.create(tmp_path, name="run1") as run:
        run.write_npz("timeseries.npz", t=t, q=q)
        run.write_npz("raw", flags=np.array([True, False]))
    final = tmp_path / "run1"
    assert entries(final) == ["raw", "timeseries.npz"]
    with np.load(final / "timeseries.npz") as data:
        assert sorted(data.files) == ["q", "t"]
        np.testing.assert_array_equal(data["t"], t)
        np.testing.assert_array_equal(data["q"], q)
    with np.load(final / "raw") as data:
        np.testing.assert_array_equal(data["flags"], [True, False])


def test_writing_after_the_block_is_rejected(tmp_path):
    with RunFolder.create(tmp_path, name="run1") as run:
        pass
    with pytest.raises(ValueError, match="closed"):
        run.write_text("late.txt", "x")
    assert entries(tmp_path / "run1") == []
