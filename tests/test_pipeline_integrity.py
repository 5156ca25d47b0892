"""Issue 10's five findings, end to end on the tiny preset: stale, partial, duplicated or corrupted
data never passes a stage (the stage runner itself: tests/test_stage.py).

Each finding test replays what went wrong before clcot_kit.core.stage existed: stale frames after
a data/ edit, duplicated demos, clean on an unfinished collection, half-written stages, corrupted
frames. The complete tiny run and a `demos` run interrupted on the way are the session's
(conftest.py `tiny_reference`, `tiny_interrupted_demos`, shared with test_faults and
test_pipeline); a test that damages a run works on a copy. The new modules
(lock, stage) are imported inside the tests that use them, so that this file also runs against
the code before issue 10, where every finding test fails on its own assertion.

A data/ edit is made in a copy of the package and its data/ folder, run as `python -m clcot_kit`
there: the data folder is fixed at import, and demos render in worker processes that import it
again, so patching it in this process would leave the frames unchanged.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import pytest
from conftest import INTERRUPTED_VAL

import clcot_kit
from clcot_kit import pipeline
from clcot_kit.core.config import get_preset
from clcot_kit.demos import files as demo_files
from clcot_kit.demos.files import DemoSet
from clcot_kit.hcot.prompts import variant_names

CODE = Path(clcot_kit.__file__).resolve().parents[1]
"""The checkout under test: subprocesses run the same code as this process."""
TINY = get_preset("tiny")
FOLDERS = {"houses": "houses", "episodes": "episodes", "random-agent": "sim",
           "demos": "demos/raw", "clean": "demos/clean", "annotate": "qa",
           "pretrain": "models/base", "finetune": "models/hcot-hd70k-confidence-h4"}  # fmt: skip
VAL_DONE = INTERRUPTED_VAL
"""Human val demos collected when the `interrupted` run was stopped (tiny has 10)."""


@dataclass
class Runs:
    base: Path
    """The run folder (<root>/tiny) of a complete `reproduce`: the session's, never changed."""
    interrupted: Path
    """A `demos` run on an empty folder, stopped after train, oracle train and VAL_DONE val
    demos: the session's, never changed."""


@pytest.fixture(scope="module")
def runs(tiny_reference, tiny_interrupted_demos) -> Runs:
    return Runs(tiny_reference.root / "tiny", tiny_interrupted_demos)


def copy_run(run: Path, tmp_path: Path) -> Path:
    """A copy of a run folder to damage (its preset's folder name kept: <tmp>/out/tiny)."""
    return Path(shutil.copytree(run, tmp_path / "out" / "tiny"))


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under `folder` by relative path, the lock file (not an artefact) left out."""
    files = (p for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".lock")
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in files}


def leftovers(run: Path) -> list[str]:
    """Work folders a failed stage must not leave behind."""
    return [p.name for p in run.rglob("*") if p.name.endswith((".partial", ".staging", ".old"))]


def cli(*args: str, run: Path, code: Path = CODE, **env: str) -> subprocess.CompletedProcess:
    """`python -m clcot_kit <args> --preset tiny --out <run's root>` with the package in `code`."""
    command = [
        sys.executable,
        "-m",
        "clcot_kit",
        *args,
        "--preset",
        "tiny",
        "--out",
        str(run.parent),
    ]
    return subprocess.run(
        command, cwd=code, env={**os.environ, **env}, capture_output=True, text=True, timeout=600
    )


def copy_kit(dest: Path, edit: Callable[[Path], None]) -> Path:
    """The package (its compiled kernels too) and data/ copied into `dest`, then `edit(data)`."""
    shutil.copytree(CODE / "clcot_kit", dest / "clcot_kit")
    shutil.copytree(CODE / "data", dest / "data")
    edit(dest / "data")
    return dest


def paint_floors(data: Path) -> None:
    """Every room type's floor in magenta, so that every demo's frames change."""
    lines = (data / "rooms.csv").read_text(encoding="utf-8").splitlines(keepends=True)
    rows = [i for i, line in enumerate(lines) if not line.startswith("#")]
    header = lines[rows[0]].strip().split(",")
    columns = [header.index(c) for c in ("floor_r", "floor_g", "floor_b")]
    for i in rows[1:]:
        fields = lines[i].rstrip("\n").split(",")
        for column, value in zip(columns, ("230", "20", "230"), strict=True):
            fields[column] = value
        lines[i] = ",".join(fields) + "\n"
    (data / "rooms.csv").write_text("".join(lines), encoding="utf-8")


@pytest.fixture(scope="module")
def painted(tmp_path_factory) -> Path:
    return copy_kit(tmp_path_factory.mktemp("painted-kit"), paint_floors)


# ---- finding 1: stale frames after a data/ edit ---------------------------------------------
def test_a_data_edit_makes_clean_refuse_the_stale_demos(runs, painted, tmp_path):
    run = copy_run(runs.base, tmp_path)
    before = tree(run / "demos")
    done = cli("clean", run=run, code=painted)
    assert done.returncode == 2, done.stdout[-3000:]
    assert (
        "error: clean: `demos` is out of date: data/rooms.csv changed since demos were collected; "
        f"run `python -m clcot_kit demos --preset tiny --out {run.parent}` first"
    ) in done.stderr
    assert tree(run / "demos") == before


def test_a_data_edit_makes_demos_render_new_frames(runs, painted, tmp_path):
    run = copy_run(runs.base, tmp_path)
    before = tree(run / "demos" / "raw")
    # stopped at its third fault point (two manifest writes, then the first demo line): one new
    # frames file is all this test needs, not 57
    done = cli("demos", run=run, code=painted, CLCOT_FAULT="demos:3:INT")
    assert "demos: building (data/rooms.csv changed since demos were collected)" in done.stdout
    assert done.returncode == 130, done.stderr[-3000:]
    staging = run / "demos" / "raw.staging"
    first = next(iter(DemoSet(staging / "train.jsonl")))
    assert (staging / first.frames["file"]).read_bytes() != before[first.frames["file"]]
    assert tree(run / "demos" / "raw") == before  # the old output stays until the new is complete


def test_a_data_edit_refuses_to_resume_a_partial_collection(runs, painted, tmp_path):
    run = copy_run(runs.interrupted, tmp_path)
    before = tree(run / "demos")
    done = cli("demos", run=run, code=painted)
    assert done.returncode == 2, done.stdout[-3000:]
    assert f"error: {run}/demos/raw.staging holds an unfinished `demos` run (" in done.stderr
    assert re.search(rf"(?<!oracle_)val: {VAL_DONE} of 10 demos collected", done.stderr)
    assert "but data/rooms.csv changed since" in done.stderr
    assert f"(`python -m clcot_kit demos --preset tiny --out {run.parent} --force`)" in done.stderr
    assert tree(run / "demos") == before


# ---- finding 2: duplicates --------------------------------------------------------------------
def test_a_second_run_on_the_same_folder_is_refused_naming_the_pid(runs, tmp_path):
    from clcot_kit.core import lock

    run = copy_run(runs.base, tmp_path)
    with lock.hold(run, "demos"):
        done = cli("demos", run=run)
    assert done.returncode == 2, done.stdout[-3000:]
    assert f"error: another `demos` run holds {run.resolve()} (pid {os.getpid()})" in done.stderr


def test_a_repeated_raw_line_is_refused_by_clean_and_removed_by_demos(runs, tmp_path):
    run = copy_run(runs.base, tmp_path)
    train = run / "demos" / "raw" / "train.jsonl"
    original = train.read_bytes()
    third = original.splitlines(keepends=True)[2]
    train.write_bytes(original + third)  # line 21 repeats line 3
    with pytest.raises(ValueError, match=re.escape(str(train))):
        pipeline.clean_demos(TINY, run)
    assert tree(run / "demos" / "clean") == tree(runs.base / "demos" / "clean")
    demo_id = json.loads(third)["demo_id"]
    repeated = rf"train\.jsonl:21: removed a repeated line of demo '{demo_id}' \(first at line 3\)"
    with pytest.warns(UserWarning, match=repeated):
        result = pipeline.build_demos(TINY, run)
    assert set(result["collected_now"].values()) == {0}  # the line is removed, nothing re-collected
    assert train.read_bytes() == original
    summary = json.loads((run / "demos" / "raw" / "summary.json").read_text(encoding="utf-8"))
    assert summary["train"]["demos"] == 20
    pipeline.clean_demos(TINY, run)
    assert tree(run / "demos") == tree(runs.base / "demos")


def test_a_repeated_clean_line_is_refused_by_annotate(runs, tmp_path):
    run = copy_run(runs.base, tmp_path)
    hd70k = run / "demos" / "clean" / "hd70k.jsonl"
    lines = hd70k.read_bytes().splitlines(keepends=True)
    hd70k.write_bytes(b"".join([lines[0], *lines]))
    with pytest.raises(ValueError, match=re.escape(str(hd70k))):
        pipeline.annotate(TINY, run, variant_names())
    assert tree(run / "qa") == tree(runs.base / "qa")
    assert leftovers(run) == []


def test_a_repeated_demo_id_is_named_by_file_and_line(runs, tmp_path):
    lines = (runs.base / "demos" / "raw" / "val.jsonl").read_bytes().splitlines(keepends=True)
    path = tmp_path / "val.jsonl"
    path.write_bytes(lines[0] + lines[1] + lines[0])
    demo_id = json.loads(lines[0])["demo_id"]
    expected = f"{path}:3: demo id {demo_id!r} appears twice (first at line 1)"
    with pytest.raises(ValueError, match=re.escape(expected)):
        DemoSet(path).check_unique()


# ---- finding 3: clean on an unfinished collection ---------------------------------------------
def test_clean_refuses_an_unfinished_collection_naming_its_progress(runs, tmp_path):
    run = copy_run(runs.interrupted, tmp_path)
    done = cli("clean", run=run)
    assert done.returncode == 2, done.stdout[-3000:]
    (line,) = done.stderr.strip().splitlines()  # one line, not a traceback
    assert line.startswith(f"error: clean: `demos` is unfinished in {run} (")
    assert re.search(r"(?<!oracle_)train: 20 of 20 demos collected", line)
    assert re.search(rf"(?<!oracle_)val: {VAL_DONE} of 10 demos collected", line)
    assert "oracle_val: 0 of 10 demos collected" in line
    assert line.endswith(
        f"; run `python -m clcot_kit demos --preset tiny --out {run.parent}` to finish it"
    )
    assert not (run / "demos" / "clean").exists()  # no Table I of 6 val demos


# ---- finding 4: a stage's files are replaced all together or not at all -----------------------
def test_a_clean_failing_half_way_leaves_the_previous_output(runs, tmp_path, monkeypatch):
    run = copy_run(runs.base, tmp_path)
    stricter = replace(TINY, cleaning=replace(TINY.cleaning, max_steps=100))  # other files
    save_demos, saved = demo_files.save_demos, []

    def failing_save(path, *args, **kwargs):
        if len(saved) == 2:
            raise OSError(28, "No space left on device", str(path))
        saved.append(path)
        return save_demos(path, *args, **kwargs)

    monkeypatch.setattr(demo_files, "save_demos", failing_save)
    with pytest.raises(OSError, match="No space left on device"):
        pipeline.clean_demos(stricter, run)
    assert len(saved) == 2
    assert tree(run / "demos" / "clean") == tree(runs.base / "demos" / "clean")
    assert leftovers(run) == []


KILL_AT_THIRD_IMAGE = """
import os, signal, sys
from clcot_kit.__main__ import main
from clcot_kit.hcot import datasets
png_bytes, written = datasets.png_bytes, []
def dying(rgb):
    if len(written) == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    written.append(rgb.shape)
    return png_bytes(rgb)
datasets.png_bytes = dying
sys.exit(main(sys.argv[1:]))
"""


def test_an_annotate_killed_after_writing_images_leaves_qa_as_it_was(runs, tmp_path):
    run = copy_run(runs.base, tmp_path)
    # --force: annotate runs again although its manifest is current
    args = ["annotate", "--preset", "tiny", "--out", str(run.parent), "--variant", "all", "--force"]
    done = subprocess.run(
        [sys.executable, "-c", KILL_AT_THIRD_IMAGE, *args],
        cwd=CODE,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]
    assert tree(run / "qa") == tree(runs.base / "qa")


def misspell_an_action(data: Path) -> None:
    path = data / "prompts" / "suggestions.toml"
    text = path.read_text(encoding="utf-8")
    assert 'agree = ["stop"]' in text
    path.write_text(text.replace('agree = ["stop"]', 'agree = ["stopp"]', 1), encoding="utf-8")


def test_a_bad_suggestion_action_fails_clearly_and_leaves_no_work_folder(runs, tmp_path):
    kit = copy_kit(tmp_path / "kit", misspell_an_action)
    run = copy_run(runs.base, tmp_path)
    done = cli("annotate", run=run, code=kit)
    assert done.returncode == 2, done.stdout[-3000:]
    assert leftovers(run) == []
    assert tree(run) == tree(runs.base)
    (line,) = done.stderr.strip().splitlines()  # refused before any work: no progress bar
    assert "data/prompts/suggestions.toml: [stop] agree: ['stopp'] must be a list of action" in line


# ---- finding 5: corrupted frames --------------------------------------------------------------
def test_corrupted_frames_are_refused_then_collected_again(runs, tmp_path, capsys):
    run = copy_run(runs.base, tmp_path)
    raw = run / "demos" / "raw"
    demo = next(iter(DemoSet(raw / "val.jsonl")))
    frames = raw / demo.frames["file"]
    original = frames.read_bytes()
    middle = len(original) // 2
    flipped = bytes(b ^ 0xFF for b in original[middle : middle + 60])
    frames.write_bytes(original[:middle] + flipped + original[middle + 60 :])
    with pytest.raises(ValueError, match=re.escape(f"{frames} is corrupted")):
        pipeline.clean_demos(TINY, run)
    damaged = rf"val\.jsonl:1: frames {re.escape(demo.frames['file'])} are damaged"
    with pytest.warns(UserWarning, match=damaged):
        result = pipeline.build_demos(TINY, run)
    assert f"demos: resuming ({frames} is corrupted" in capsys.readouterr().out
    assert result["collected_now"] == {"train": 0, "oracle_train": 0, "val": 1, "oracle_val": 0}
    assert frames.read_bytes() == original
    pipeline.clean_demos(TINY, run)
    assert tree(run / "demos") == tree(runs.base / "demos")


def test_reproduce_twice_skips_every_stage_the_second_time(runs, tmp_path, capsys):
    run = copy_run(runs.base, tmp_path)
    pipeline.reproduce(TINY, run)
    out = capsys.readouterr().out
    skipped = [
        f"{stage}: up to date ({run / folder}/), skipped" for stage, folder in FOLDERS.items()
    ]
    assert [line for line in out.splitlines() if "up to date" in line] == skipped
    assert "building" not in out and "resuming" not in out
    assert tree(run) == tree(runs.base)
