"""One run folder, one writer: an advisory lock on `runs/<preset>/.lock`.

Two stages writing one run folder at once would interleave lines and swap folders under each
other, so every stage holds the folder's lock while it runs. The lock is `fcntl.flock` on the
file: the kernel drops it when its process dies, however it dies, so a lock left by a killed run
is never in the way. The file also names its holder (pid, stage), so a refused run says who
holds it, and a run that takes over from a killed one says so.

The lock is re-entrant within a process: `reproduce` holds it across its stages, and each stage
takes it again for itself.
"""

from __future__ import annotations

import fcntl
import json
import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_FILE = ".lock"
"""The lock's file name inside a run folder (not an artefact: comparisons leave it out)."""

_held: dict[Path, list] = {}  # run folder -> [open file, depth]


class LockBusy(ValueError):
    """Another process holds the run folder's lock."""


@contextmanager
def hold(run: Path, stage: str) -> Iterator[None]:
    """Hold `run`'s lock for `stage`; refuse at once (LockBusy) if another process holds it."""
    run = Path(run).resolve()
    if run in _held:
        _held[run][1] += 1
        try:
            yield
        finally:
            _held[run][1] -= 1
        return
    f = _acquire(run, stage)
    _held[run] = [f, 1]
    try:
        yield
    finally:
        del _held[run]
        f.seek(0)
        f.truncate()  # released cleanly: no holder to report next time
        f.close()


def is_held(run: Path) -> bool:
    """Whether this process holds `run`'s lock."""
    return Path(run).resolve() in _held


def _acquire(run: Path, stage: str):
    run.mkdir(parents=True, exist_ok=True)
    f = open(run / LOCK_FILE, "a+", encoding="utf-8")  # noqa: SIM115 - kept open while held
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _holder(f)
        f.close()
        raise LockBusy(
            f"another `{holder.get('stage', '?')}` run holds {_show(run)} "
            f"(pid {holder.get('pid', '?')}); wait for it to finish or stop it, then rerun"
        ) from None
    previous = _holder(f)
    if previous.get("pid") and previous["pid"] != os.getpid():
        warnings.warn(
            f"{_show(run)}: took over the lock of a `{previous.get('stage', '?')}` run that was "
            f"killed (pid {previous['pid']}); its unfinished work is resumed or discarded",
            stacklevel=4,
        )
    f.seek(0)
    f.truncate()
    f.write(json.dumps({"pid": os.getpid(), "stage": stage}) + "\n")
    f.flush()
    return f


def _holder(f) -> dict:
    f.seek(0)
    try:
        return json.loads(f.read() or "{}")
    except ValueError:
        return {}


def _show(path: Path) -> str:
    try:
        return path.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)
