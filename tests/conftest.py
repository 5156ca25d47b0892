"""Shared test settings: one thread, offline, a non-interactive matplotlib backend; and the two
tiny runs the end-to-end tests share (each built once per session)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def tiny_reference(tmp_path_factory):
    """One uninterrupted `python -m clcot_kit reproduce --preset tiny` in a fresh process, its
    fault points counted (tests/faults.py `reference`): the expected files of test_faults' kill
    trials, one of test_pipeline's two byte-for-byte runs, and test_pipeline_integrity's
    complete run. A full tiny reproduce costs a minute or two: it is built once per session.

    Read only: every test that changes a run works on a copy (`ref.root / "tiny"` is the run
    folder; `ref.files` its sha256 per file when it was made)."""
    import faults  # tests/faults.py: pytest puts tests/ on sys.path

    return faults.reference(tmp_path_factory.mktemp("tiny-reference"))


INTERRUPTED_VAL = 6
"""Human val demos `tiny_interrupted_demos` holds (tiny has 10)."""


@pytest.fixture(scope="session")
def tiny_interrupted_demos(tmp_path_factory):
    """<root>/tiny after `demos` on an empty folder was stopped by a Ctrl-C between two demos,
    after train, oracle train and INTERRUPTED_VAL val demos: its half-collected staging folder.
    Read only: test_pipeline_integrity's refusals and test_pipeline's `demos` alone (which
    finishes the collection) work on copies."""
    from clcot_kit import pipeline
    from clcot_kit.core.config import get_preset
    from clcot_kit.demos.collect import raw_tasks
    from clcot_kit.demos.files import DemoWriter

    tiny = get_preset("tiny")
    run = tmp_path_factory.mktemp("interrupted") / "tiny"
    human, oracle = raw_tasks(tiny, "train")
    stop_at, appended, append = len(human) + len(oracle) + INTERRUPTED_VAL, [], DemoWriter.append

    def interrupting_append(writer, demo):
        if len(appended) == stop_at:
            raise KeyboardInterrupt  # a Ctrl-C between two demos
        append(writer, demo)
        appended.append(demo.demo_id)

    with pytest.MonkeyPatch.context() as patch, pytest.raises(KeyboardInterrupt):
        patch.setattr(DemoWriter, "append", interrupting_append)
        pipeline.build_demos(tiny, run)
    return run
