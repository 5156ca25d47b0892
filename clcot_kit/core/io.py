"""Writing and reading the kit's files safely: atomic writes, text without a byte-order mark.

Every artefact is written through `write_atomic` (a temporary file in the same folder, fsync,
rename), so an interrupted write leaves the old file or the new one, never half of one.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from clcot_kit.core import faults


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write text or bytes to `path` through a temporary file and a rename (never half-written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())  # on disk before the rename: a power cut leaves old or new
        os.chmod(tmp, 0o644)  # mkstemp makes files private; artefacts are meant to be shared
        faults.point(f"write_atomic: before rename ({path.name})")
        os.replace(tmp, path)
        faults.point(f"write_atomic: after rename ({path.name})")
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_text(path: str | Path) -> str:
    """A text file's content, without a UTF-8 byte-order mark (spreadsheet programs write one,
    and it would otherwise stick to the first column's name as an invisible character)."""
    return Path(path).read_text(encoding="utf-8-sig")
