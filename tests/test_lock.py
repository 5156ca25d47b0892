"""The run folder's lock (clcot_kit.core.lock): one writer per run folder, across processes.

The other process in these tests loads lock.py by its path (it imports only the standard
library), so that it starts in milliseconds instead of importing the whole kit.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from clcot_kit.core import lock

HOLDER = """
import importlib.util, os, signal, sys
spec = importlib.util.spec_from_file_location("lock", sys.argv[1])
lock = importlib.util.module_from_spec(spec)
spec.loader.exec_module(lock)
with lock.hold(sys.argv[2], sys.argv[3]):
    if sys.argv[4] == "kill":
        os.kill(os.getpid(), signal.SIGKILL)  # dies holding it: no cleanup of any kind
    print("held", flush=True)
    sys.stdin.read()  # hold it until the test closes our stdin
"""


def start_holder(run: Path, stage: str, then: str = "wait") -> subprocess.Popen:
    """Another process taking `run`'s lock for `stage` (and holding it, or dying with it)."""
    args = [sys.executable, "-c", HOLDER, lock.__file__, str(run), stage, then]
    return subprocess.Popen(
        args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def holder_file(run: Path) -> str:
    return (run / lock.LOCK_FILE).read_text(encoding="utf-8")


def test_a_second_process_is_refused_naming_the_holders_pid_and_stage(tmp_path):
    run = tmp_path / "tiny"
    holder = start_holder(run, "annotate")
    try:
        assert holder.stdout.readline() == "held\n", holder.stderr.read()
        expected = (
            rf"another `annotate` run holds {re.escape(str(run.resolve()))} \(pid {holder.pid}\)"
        )
        with pytest.raises(lock.LockBusy, match=expected), lock.hold(run, "clean"):
            pytest.fail("the lock was taken while another process held it")
        assert not lock.is_held(run)
    finally:
        holder.communicate("")  # closes its stdin: it releases the lock and exits
    assert holder.returncode == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # released cleanly: nothing to take over, no warning
        with lock.hold(run, "clean"):
            assert json.loads(holder_file(run)) == {"pid": os.getpid(), "stage": "clean"}


def test_the_lock_is_reentrant_and_held_until_the_outermost_exit(tmp_path):
    run = tmp_path / "tiny"
    with lock.hold(run, "reproduce"):
        with lock.hold(run, "demos"):  # what each stage of `reproduce` does
            assert lock.is_held(run)
        assert lock.is_held(run)
        assert json.loads(holder_file(run)) == {"pid": os.getpid(), "stage": "reproduce"}
        other = start_holder(run, "demos")
        _, err = other.communicate("")
        assert other.returncode == 1
        assert f"another `reproduce` run holds {run.resolve()} (pid {os.getpid()})" in err
    assert not lock.is_held(run)
    assert holder_file(run) == ""


def test_the_lock_is_released_when_the_stage_fails(tmp_path):
    run = tmp_path / "tiny"
    with pytest.raises(RuntimeError, match="the build failed"), lock.hold(run, "clean"):
        raise RuntimeError("the build failed")
    assert not lock.is_held(run)
    other = start_holder(run, "demos")
    try:
        assert other.stdout.readline() == "held\n", other.stderr.read()
    finally:
        other.communicate("")
    assert other.returncode == 0


def test_a_lock_left_by_a_killed_run_is_taken_over_with_a_warning(tmp_path):
    run = tmp_path / "tiny"
    killed = start_holder(run, "demos", then="kill")
    killed.communicate("")
    assert killed.returncode == -signal.SIGKILL
    assert json.loads(holder_file(run)) == {"pid": killed.pid, "stage": "demos"}
    expected = rf"took over the lock of a `demos` run that was killed \(pid {killed.pid}\)"
    with pytest.warns(UserWarning, match=expected), lock.hold(run, "clean"):
        assert lock.is_held(run)
        assert json.loads(holder_file(run)) == {"pid": os.getpid(), "stage": "clean"}
    assert not lock.is_held(run)
