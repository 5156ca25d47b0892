"""Fault-injection points: the places where a test kills a stage to prove it survives.

A stage calls `point("label")` at each moment a crash could hurt: before and after each atomic
rename, after each demonstration line, after each annotated demonstration, between the two
renames that swap a staging folder in. Normally `point` does nothing (one environment lookup).

Two environment variables turn it on, in the main process only (pool workers never fire):

    CLCOT_FAULT=<stage>:<n>:<INT|KILL>  at the n-th point met while <stage> runs, send this
                                        process SIGINT (a Ctrl-C) or SIGKILL (no cleanup at all)
    CLCOT_FAULT_LOG=<path>              append "<stage>\\t<label>" per point met (to count them)

tests/faults.py drives both: it counts the points of an uninterrupted `reproduce`, kills
reruns at points drawn at random, and checks every final file against the uninterrupted run.
"""

from __future__ import annotations

import multiprocessing
import os
import signal

_stage: str | None = None
_count = 0


def set_stage(name: str | None) -> None:
    """Called by clcot_kit.core.stage when a stage starts building (and with None when it ends)."""
    global _stage, _count
    _stage, _count = name, 0


def point(label: str) -> None:
    """A place where a fault may be injected (see the module docstring)."""
    spec, log = os.environ.get("CLCOT_FAULT"), os.environ.get("CLCOT_FAULT_LOG")
    if not (spec or log) or _stage is None or multiprocessing.parent_process() is not None:
        return
    global _count
    _count += 1
    if log:
        with open(log, "a", encoding="utf-8") as f:
            f.write(f"{_stage}\t{label}\n")
    if spec:
        stage, n, sig = parse_fault(spec)
        if stage == _stage and n == _count:
            if sig == "INT":  # a run started in the background inherits SIGINT ignored
                signal.signal(signal.SIGINT, signal.default_int_handler)
            os.kill(os.getpid(), signal.SIGINT if sig == "INT" else signal.SIGKILL)


def parse_fault(spec: str) -> tuple[str, int, str]:
    """`"demos:12:KILL"` -> ("demos", 12, "KILL"); a malformed value is a clear error."""
    parts = spec.split(":")
    if len(parts) != 3 or not parts[1].isdigit() or parts[2] not in ("INT", "KILL"):
        raise ValueError(
            f"CLCOT_FAULT={spec!r}: expected <stage>:<n>:<INT|KILL>, e.g. demos:12:KILL"
        )
    return parts[0], int(parts[1]), parts[2]
