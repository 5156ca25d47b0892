"""Writing one benchmark's section of benchmarks/RESULTS.md (shared by the benchmark scripts).

Each benchmark owns the block between `<!-- name:start -->` and `<!-- name:end -->`; everything
else in the file (the notes people write) is left as it is. The file is replaced atomically.
"""

from __future__ import annotations

import datetime
import os
import platform
import re
from pathlib import Path

import clcot_kit
from clcot_kit.core.io import write_atomic

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def markdown_table(rows: list[tuple[str, str]]) -> str:
    lines = ["| measure | value |", "| --- | --- |"] + [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(lines)


def machine_stamp(details: str) -> str:
    """ "<date>, <machine>, <cores> cores, <details>": the first line of every section."""
    return f"{datetime.date.today()}, {platform.machine()}, {os.cpu_count()} cores, {details}"


def publish(name: str, title: str, stamp: str, rows: list[tuple[str, str]], record: bool) -> None:
    """Print a benchmark's section (title, "Measured <stamp>.", its table) and, if `record`,
    write it into RESULTS.md as the `name` block."""
    section = f"## {title} (benchmarks/{name}.py)\n\nMeasured {stamp}.\n\n{markdown_table(rows)}\n"
    print(section)
    if record:
        record_section(name, section)


def record_section(name: str, section: str, path: Path = RESULTS) -> None:
    """Replace (or append) the `name` block of the results file with `section`."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    block = f"{start}\n{section}{end}"
    text = path.read_text() if path.exists() else "# Benchmark results\n\n"
    if start in text:
        text = re.sub(re.escape(start) + ".*?" + re.escape(end), lambda _m: block, text, flags=re.S)
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    write_atomic(path, text)
    print(f"recorded in {path}")


def source_stamp() -> dict[str, int]:
    """Modification times of the package's modules (every subpackage): spawned workers import
    them afresh, so an edit during a run would make its parts measure different code."""
    package = Path(clcot_kit.__file__).parent
    return {p.relative_to(package).as_posix(): p.stat().st_mtime_ns for p in package.rglob("*.py")}
