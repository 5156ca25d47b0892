"""The stage runner (clcot_kit.core.stage) on toy stages: skipping, rebuilding and saying why,
atomic swaps, resuming, refusing a changed resume, upstream checks, option-named folders."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from clcot_kit.core.config import get_preset

TINY = get_preset("tiny")


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under `folder` by relative path, the lock file (not an artefact) left out."""
    files = (p for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".lock")
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in files}


def leftovers(run: Path) -> list[str]:
    """Work folders a failed stage must not leave behind."""
    return [p.name for p in run.rglob("*") if p.name.endswith((".staging", ".old"))]


# ---- run_stage on toy stages (no simulation: each test takes milliseconds) ---------------------
@pytest.fixture
def toy(monkeypatch):
    """clcot_kit.core.stage with three toy stages: `toy`, the resumable `toy-long` (three items),
    and `toy-down`, which reads toy-long."""
    from clcot_kit.core import stage

    for spec in (
        stage.StageSpec("toy", "toy", (), ("camera",), ("rooms.csv",), "toys were made"),
        stage.StageSpec("toy-long", "long", (), (), (), "toys were made", resumable=True,
                        unit="toys made"),
        stage.StageSpec("toy-down", "down", ("toy-long",), (), (), "toys were sold"),
    ):  # fmt: skip
        monkeypatch.setitem(stage.STAGES, spec.name, spec)
    return stage


def writes(text: str, fail: BaseException | None = None) -> Callable:
    """A build writing a.txt and sub/b.txt, then raising `fail` if given."""

    def build(stage_run):
        (stage_run.staging / "a.txt").write_text(text, encoding="utf-8")
        (stage_run.staging / "sub").mkdir(exist_ok=True)
        (stage_run.staging / "sub" / "b.txt").write_text("b", encoding="utf-8")
        if fail is not None:
            raise fail
        return {"a": text}

    return build


def make_toys(stop_at: int | None = None, seen: list | None = None) -> Callable:
    """A resumable build of items/0..2.txt that skips items already there (raising
    KeyboardInterrupt before item `stop_at`); records (resumed, items found) in `seen`."""

    def build(stage_run):
        stage_run.expect({"items": 3})
        items = stage_run.staging / "items"
        items.mkdir(exist_ok=True)
        if seen is not None:
            seen.append((stage_run.resumed, sorted(p.name for p in items.iterdir())))
        for i in range(3):
            if i == stop_at:
                raise KeyboardInterrupt
            if not (items / f"{i}.txt").exists():
                (items / f"{i}.txt").write_text(str(i), encoding="utf-8")
        return {"items": 3}

    return build


def test_a_stage_builds_once_then_is_skipped_in_one_line(toy, tmp_path, capsys):
    from clcot_kit.core.manifest import Manifest, file_sha256

    run = tmp_path / "tiny"
    assert toy.run_stage("toy", TINY, run, writes("1")) == {"a": "1"}
    assert toy.run_stage("toy", TINY, run, writes("never")) == {"up_to_date": str(run / "toy")}
    out = capsys.readouterr().out.splitlines()
    assert out == ["toy: building (first run)", f"toy: up to date ({run / 'toy'}/), skipped"]
    manifest = Manifest.read(run / "toy")
    assert manifest.complete and sorted(manifest.outputs) == ["a.txt", "sub/b.txt"]
    assert manifest.inputs["data"] == {"rooms.csv": file_sha256(toy.DATA_DIR / "rooms.csv")}
    assert manifest.inputs["preset"]["camera.height"] == 64
    assert sorted(p.name for p in run.iterdir()) == [".lock", "toy"]


def test_a_changed_input_or_a_damaged_file_rebuilds_saying_why(toy, tmp_path, capsys):
    run = tmp_path / "tiny"
    toy.run_stage("toy", TINY, run, writes("1"), params={"k": 1})
    toy.run_stage("toy", TINY, run, writes("2"), params={"k": 2})
    (run / "toy" / "a.txt").write_text("hand-edited", encoding="utf-8")
    toy.run_stage("toy", TINY, run, writes("3"), params={"k": 2})
    (run / "toy" / ".a.txt.x1y2.tmp").write_text("", encoding="utf-8")  # a killed write_atomic
    lower = replace(TINY, camera=replace(TINY.camera, height=32))
    toy.run_stage("toy", lower, run, writes("4"), params={"k": 2})
    assert capsys.readouterr().out.splitlines() == [
        "toy: building (first run)",
        "toy: building (option k changed (1 -> 2) since toys were made)",
        f"toy: building ({run}/toy/a.txt is corrupted or changed since it was written)",
        "toy: building (preset field camera.height changed (64 -> 32) since toys were made)",
    ]
    assert tree(run / "toy")["a.txt"] == b"4"
    assert not (run / "toy" / ".a.txt.x1y2.tmp").exists()


def test_a_failed_build_leaves_the_previous_output_and_no_staging(toy, tmp_path):
    run = tmp_path / "tiny"
    toy.run_stage("toy", TINY, run, writes("1"), params={"k": 1})
    before = tree(run / "toy")
    with pytest.raises(RuntimeError, match="half way"):
        toy.run_stage("toy", TINY, run, writes("2", RuntimeError("half way")), params={"k": 2})
    assert tree(run / "toy") == before
    assert leftovers(run) == []


def test_an_interrupted_resumable_stage_resumes_its_staging(toy, tmp_path, capsys):
    run, seen = tmp_path / "tiny", []
    with pytest.raises(KeyboardInterrupt):
        toy.run_stage("toy-long", TINY, run, make_toys(stop_at=2, seen=seen))
    assert not (run / "long").exists()
    toy.run_stage("toy-long", TINY, run, make_toys(seen=seen))
    assert seen == [(False, []), (True, ["0.txt", "1.txt"])]
    assert "toy-long: resuming (items: 2 of 3 toys made)" in capsys.readouterr().out
    assert sorted(tree(run / "long")) == [
        "items/0.txt",
        "items/1.txt",
        "items/2.txt",
        "manifest.json",
    ]
    with pytest.raises(KeyboardInterrupt):  # a ValueError (bad input) would leave nothing
        toy.run_stage("toy-long", TINY, run, make_toys(stop_at=0), params={"k": 1})
    with pytest.raises(ValueError, match="bad input"):
        toy.run_stage("toy-long", TINY, run, writes("x", ValueError("bad input")), params={"k": 1})
    assert leftovers(run) == []


def test_a_resume_with_other_inputs_is_refused_unless_forced(toy, tmp_path):
    run, seen = tmp_path / "tiny", []
    with pytest.raises(KeyboardInterrupt):
        toy.run_stage("toy-long", TINY, run, make_toys(stop_at=1), params={"k": 1})
    with pytest.raises(ValueError) as refused:
        toy.run_stage("toy-long", TINY, run, make_toys(seen=seen), params={"k": 2})
    message = str(refused.value)
    progress = "(items: 1 of 3 toys made), but option k changed (1 -> 2)"
    assert message.startswith(f"{run}/long.staging holds an unfinished `toy-long` run {progress}")
    assert message.endswith(
        f"(`python -m clcot_kit toy-long --preset tiny --out {tmp_path} --force`)"
    )
    assert seen == [] and (run / "long.staging" / "items" / "0.txt").exists()
    toy.run_stage("toy-long", TINY, run, make_toys(seen=seen), params={"k": 2}, force=True)
    assert seen == [(False, [])]


def test_a_swap_stopped_half_way_is_finished_or_undone_at_the_next_start(
    toy, tmp_path, monkeypatch
):
    run = tmp_path / "tiny"
    toy.run_stage("toy", TINY, run, writes("1"), params={"k": 1})
    toy.run_stage("toy-long", TINY, run, make_toys(), params={"k": 1})
    point = toy.faults.point

    def stop_between_renames(label):
        point(label)
        if label == "swap: old output moved aside":
            raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(toy.faults, "point", stop_between_renames)
        for name in ("toy", "toy-long"):
            with pytest.raises(KeyboardInterrupt):
                toy.run_stage(name, TINY, run, writes("2"), params={"k": 2})
    assert not (run / "toy").exists() and not (run / "long").exists()
    # toy's staging was deleted (not resumable): its old output comes back
    assert toy.run_stage("toy", TINY, run, writes("never"), params={"k": 1}) == {
        "up_to_date": str(run / "toy")
    }
    # toy-long's staging was complete and kept: the swap is finished
    result = toy.run_stage("toy-long", TINY, run, writes("never"), params={"k": 2})
    assert result == {"up_to_date": str(run / "long")} and tree(run / "long")["a.txt"] == b"2"
    assert leftovers(run) == []


def test_a_stage_refuses_an_upstream_that_is_missing_unfinished_or_damaged(toy, tmp_path, capsys):
    run = tmp_path / "tiny"
    fix = f"run `python -m clcot_kit toy-long --preset tiny --out {tmp_path}`"
    with pytest.raises(toy.StageNotReady) as missing:
        toy.run_stage("toy-down", TINY, run, writes("d"))
    assert str(missing.value) == f"toy-down: `toy-long` has not been run in {run}; {fix} first"
    with pytest.raises(KeyboardInterrupt):
        toy.run_stage("toy-long", TINY, run, make_toys(stop_at=1))
    with pytest.raises(toy.StageNotReady) as unfinished:
        toy.run_stage("toy-down", TINY, run, writes("d"))
    assert str(unfinished.value) == (
        f"toy-down: `toy-long` is unfinished in {run} (items: 1 of 3 toys made); {fix} to finish it"
    )
    toy.run_stage("toy-long", TINY, run, make_toys())
    (run / "long" / "items" / "0.txt").write_text("9", encoding="utf-8")
    with pytest.raises(toy.StageNotReady) as damaged:
        toy.run_stage("toy-down", TINY, run, writes("d"))
    assert str(damaged.value) == (f"toy-down: {run}/long/items/0.txt is corrupted or changed since "
                                  f"it was written; {fix} to rebuild it")  # fmt: skip
    toy.run_stage("toy-long", TINY, run, make_toys())  # repaired (rebuilt: not repairable)
    toy.run_stage("toy-down", TINY, run, writes("d"))
    toy.run_stage("toy-long", TINY, run, make_toys(), params={"k": 2})
    toy.run_stage("toy-down", TINY, run, writes("d"))
    assert capsys.readouterr().out.splitlines()[-1] == (
        "toy-down: building (the toy-long stage's output changed since toys were sold)"
    )


def test_an_option_can_name_the_stage_folder(toy, monkeypatch, tmp_path):
    spec = toy.StageSpec("toy-export", "exports/{variant}", (), (), (), "toys were exported")
    monkeypatch.setitem(toy.STAGES, spec.name, spec)
    run = tmp_path / "tiny"
    toy.run_stage("toy-export", TINY, run, writes("h"), params={"variant": "hcot"})
    toy.run_stage("toy-export", TINY, run, writes("p"), params={"variant": "pure_text"})
    assert tree(run / "exports" / "hcot")["a.txt"] == b"h"
    assert tree(run / "exports" / "pure_text")["a.txt"] == b"p"


def test_an_output_made_with_more_options_serves_fewer(toy, monkeypatch, tmp_path, capsys):
    spec = toy.StageSpec("toy-many", "many", (), (), (), "toys were made", subset_options=("v",))
    monkeypatch.setitem(toy.STAGES, spec.name, spec)
    run = tmp_path / "tiny"
    toy.run_stage("toy-many", TINY, run, writes("ab"), params={"v": ["a", "b"]})
    assert toy.run_stage("toy-many", TINY, run, writes("never"), params={"v": ["b"]}) == {
        "up_to_date": str(run / "many")
    }
    toy.run_stage("toy-many", TINY, run, writes("c"), params={"v": ["c"]})  # not covered
    assert tree(run / "many")["a.txt"] == b"c"
    assert (
        capsys.readouterr().out.splitlines()[-1].startswith("toy-many: building (option v changed")
    )
