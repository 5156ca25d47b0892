"""Demonstration files: JSONL records, one compressed frames file per demonstration, guarantees.

* `<name>.jsonl` - one `Demo.to_json_line()` per line (clcot_kit.demos.record). A line is appended,
  flushed and fsync'ed as one unit (`DemoWriter`), so a crash loses at most the line being
  written, and `DemoWriter` removes that partial line (and any repeated id) when the collection
  resumes. Each line records its frames file's SHA-256 (`frames.sha256`).
* `frames/<name>/<demo_id>.npz` - RGB (T, H, W, 3) uint8 and depth (T, H, W) uint16 millimetres
  in a deflate-compressed zip that `np.load` reads. It is written with a fixed timestamp, so the
  same arrays always give the same bytes (reproducible artefacts, cacheable by hash).
* Reading is lazy (`DemoSet` only indexes line offsets) and every error names the file, the
  line and the field, so one bad record never hides which one it is, and with `errors="skip"`
  the rest of the file stays usable.
"""

from __future__ import annotations

import io
import json
import os
import warnings
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from clcot_kit.core.io import write_atomic
from clcot_kit.demos.record import Demo

_FIXED_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_MAX_DEPTH_MM = np.iinfo(np.uint16).max


# ---- frames ------------------------------------------------------------------------------------
def save_frames(path: str | Path, rgb: np.ndarray, depth: np.ndarray) -> Path:
    """Write RGB (T, H, W, 3) uint8 and depth (T, H, W) metres as one deterministic .npz.

    Depth is stored as uint16 millimetres (1 mm resolution, 65.5 m range): a quarter of float32's
    size before compression, and exact to the camera's precision that matters here. The file
    is written atomically.
    """
    rgb, depth = np.asarray(rgb), np.asarray(depth)
    if rgb.dtype != np.uint8 or rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"{path}: rgb must be (T, H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if depth.ndim != 3 or depth.shape != rgb.shape[:3]:
        raise ValueError(f"{path}: depth must be (T, H, W) = {rgb.shape[:3]}, got {depth.shape}")
    # float32 arithmetic is exact enough (mm values < 2**24) and faster than float64 here
    mm = np.asarray(depth, dtype=np.float32) * np.float32(1000.0)
    np.nan_to_num(mm, copy=False, nan=0.0, posinf=_MAX_DEPTH_MM, neginf=0.0)
    np.clip(np.rint(mm, out=mm), 0, _MAX_DEPTH_MM, out=mm)
    depth_mm = mm.astype(np.uint16)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, array in (("rgb", rgb), ("depth_mm", depth_mm)):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_FIXED_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16  # the same permission bits on every machine
            with archive.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.ascontiguousarray(array), allow_pickle=False)
    return write_atomic(path, buffer.getvalue())


def load_frames(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a frames file: (rgb (T, H, W, 3) uint8, depth (T, H, W) float32 metres).

    A missing, truncated or corrupted file raises ValueError naming the file and the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"frames file {path} does not exist")
    try:
        with zipfile.ZipFile(path) as archive:
            # read() checks each entry's CRC, so flipped bytes are caught, not loaded silently
            rgb = _read_npy(archive.read("rgb.npy"))
            depth_mm = _read_npy(archive.read("depth_mm.npy"))
    except KeyError as err:
        raise ValueError(
            f"frames file {path} lacks an entry ({err}); expected rgb, depth_mm"
        ) from None
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as err:
        raise ValueError(f"frames file {path} is truncated or corrupted ({err})") from None
    if rgb.dtype != np.uint8 or rgb.ndim != 4 or depth_mm.shape != rgb.shape[:3]:
        raise ValueError(
            f"frames file {path} holds rgb {rgb.shape} {rgb.dtype} and depth {depth_mm.shape}; "
            "expected (T, H, W, 3) uint8 and (T, H, W)"
        )
    return rgb, depth_mm.astype(np.float32) / np.float32(1000.0)


def _read_npy(data: bytes) -> np.ndarray:
    return np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)


# ---- writing, resumably -------------------------------------------------------------------------
class DemoWriter:
    """Append demos to a JSONL file, one fsync'ed line each, so a collection can resume.

    On open, the file is repaired (rewritten atomically, with a warning naming `file:line`): a
    partial last line left by a crash (no trailing newline, or not valid JSON) is removed, and so
    is every line repeating an earlier line's demo id (two runs appending at once, a paste).
    `done_ids` then lists every demo in the file, so a resumed collection skips them.

    Contract: write a demo's frames file (`save_frames`) *before* `append(demo)`. A line is then
    never on disk without its frames; a crash between the two leaves only an orphan frames file,
    which the resumed run overwrites. `append` checks that the frames file exists.
    """

    def __init__(self, jsonl_path: str | Path) -> None:
        self.path = Path(jsonl_path)
        self.done_ids: set[str] = set()
        self._lines: list[bytes] = []
        self._repair_and_index()
        self._file = open(self.path, "ab")  # noqa: SIM115 - closed by close() / __exit__

    def _repair_and_index(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not self.path.exists():
            return
        lines = self.path.read_bytes().splitlines(keepends=True)
        first_at: dict[str, int] = {}
        for lineno, line in enumerate(lines, start=1):
            problem = _line_problem(line)
            if problem and lineno == len(lines):
                self._warn(lineno, f"removed a partial line ({problem}), left by an interrupted "
                           "write; that demo will be collected again")  # fmt: skip
            elif problem:
                raise ValueError(
                    f"{self.path}:{lineno}: {problem}; only the last line can be "
                    "repaired automatically, fix or remove this one"
                )
            elif line.strip():
                demo_id = json.loads(line)["demo_id"]
                if demo_id in first_at:
                    self._warn(lineno, f"removed a repeated line of demo {demo_id!r} (first at "
                               f"line {first_at[demo_id]})")  # fmt: skip
                    continue
                first_at[demo_id] = lineno
                self._lines.append(line)
        self.done_ids = set(first_at)
        if len(self._lines) != sum(1 for line in lines if line.strip()):
            write_atomic(self.path, b"".join(self._lines))

    def _warn(self, lineno: int, message: str) -> None:
        warnings.warn(f"{self.path}:{lineno}: {message}", stacklevel=4)

    def lines(self) -> Iterator[tuple[int, Demo]]:
        """(line number, demo) of every line in the file, parsed and validated."""
        for lineno, line in enumerate(self._lines, start=1):
            yield lineno, Demo.from_dict(json.loads(line), where=f"{self.path}:{lineno}")

    def drop(self, demo_ids: set[str]) -> None:
        """Remove these demos' lines (the file is rewritten atomically)."""
        if demo_ids & self.done_ids:
            keep = [ln for ln in self._lines if json.loads(ln)["demo_id"] not in demo_ids]
            self._rewrite(keep)

    def reorder(self, order: list[str]) -> None:
        """Put the lines in the order of `order` (ids not in it last, in file order)."""
        rank = {demo_id: i for i, demo_id in enumerate(order)}
        lines = sorted(self._lines, key=lambda ln: rank.get(json.loads(ln)["demo_id"], len(rank)))
        if lines != self._lines:
            self._rewrite(lines)

    def _rewrite(self, lines: list[bytes]) -> None:
        self._file.close()
        write_atomic(self.path, b"".join(lines))
        self._lines = list(lines)
        self.done_ids = {json.loads(ln)["demo_id"] for ln in lines}
        self._file = open(self.path, "ab")  # noqa: SIM115

    def append(self, demo: Demo) -> None:
        """Write one demo as one line, then flush and fsync it; a duplicate id raises."""
        if demo.demo_id in self.done_ids:
            raise ValueError(f"{self.path}: demo id {demo.demo_id!r} is already in the file")
        line = demo.to_json_line()
        Demo.from_dict(json.loads(line), where=f"{self.path}: demo {demo.demo_id!r}")
        if demo.frames is not None and not (self.path.parent / demo.frames["file"]).is_file():
            raise ValueError(
                f"{self.path}: demo {demo.demo_id!r} points to frames {demo.frames['file']!r}, "
                "which do not exist; save the frames before appending the demo"
            )
        self._file.write(line.encode())
        self._file.flush()
        os.fsync(self._file.fileno())
        self._lines.append(line.encode())
        self.done_ids.add(demo.demo_id)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _line_problem(line: bytes) -> str:
    """Why a raw line is not a complete demo line ('' when it is, or when it is blank)."""
    if not line.strip():
        return ""
    if not line.endswith(b"\n"):
        return "no trailing newline"
    try:
        d = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        return f"not valid JSON ({err})"
    if not (isinstance(d, dict) and isinstance(d.get("demo_id"), str)):
        return "no 'demo_id' string"
    return ""


# ---- reading, lazily ----------------------------------------------------------------------------
class DemoSet:
    """A demos JSONL file read lazily: opening only indexes where each line starts.

    `ds[i]` parses and validates line i; iteration, `ids()` and `filter()` walk the file.
    errors="raise" (default): the first bad line read raises ValueError naming `path:line` and
    the field. errors="skip": iteration, `ids()` and `filter()` skip bad lines, warn once per
    line and list them in `bad_lines`, so the rest stays usable (`ds[i]` of a bad line still
    raises: there is no Demo to return).
    """

    def __init__(self, jsonl_path: str | Path, errors: str = "raise") -> None:
        if errors not in ("raise", "skip"):
            raise ValueError(f"errors is {errors!r}; allowed values are 'raise', 'skip'")
        self.path = Path(jsonl_path)
        if not self.path.is_file():
            raise ValueError(f"demos file {self.path} does not exist")
        self.errors = errors
        self._bad: dict[int, str] = {}
        self._index = self._index_lines()  # [(line number, byte offset, byte length)]

    def _index_lines(self) -> list[tuple[int, int, int]]:
        index, offset = [], 0
        with open(self.path, "rb") as f:
            for lineno, line in enumerate(f, start=1):
                if line.strip():
                    index.append((lineno, offset, len(line)))
                offset += len(line)
        return index

    @property
    def bad_lines(self) -> list[str]:
        """Messages for the bad lines met so far (errors="skip")."""
        return [self._bad[k] for k in sorted(self._bad)]

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, i: int) -> Demo:
        lineno, offset, length = self._index[i]
        with open(self.path, "rb") as f:
            f.seek(offset)
            raw = f.read(length)
        where = f"{self.path}:{lineno}"
        if not raw.endswith(b"\n"):
            raise ValueError(f"{where}: line is truncated (no trailing newline)")
        try:
            d = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{where}: not valid JSON ({err})") from None
        return Demo.from_dict(d, where=where)

    def __iter__(self) -> Iterator[Demo]:
        for i in range(len(self._index)):
            demo = self._get_or_skip(i)
            if demo is not None:
                yield demo

    def _get_or_skip(self, i: int) -> Demo | None:
        try:
            return self[i]
        except ValueError as err:
            if self.errors == "raise":
                raise
            lineno = self._index[i][0]
            if lineno not in self._bad:
                self._bad[lineno] = str(err)
                warnings.warn(f"skipping bad line: {err}", stacklevel=3)
            return None

    def ids(self) -> list[str]:
        """Demo ids in file order."""
        return [demo.demo_id for demo in self]

    def check_unique(self) -> None:
        """Raise ValueError naming `file:line` if a demo id appears on two lines."""
        first_at: dict[str, int] = {}
        for i, demo in enumerate(self):
            lineno = self._index[i][0]
            if demo.demo_id in first_at:
                raise ValueError(
                    f"{self.path}:{lineno}: demo id {demo.demo_id!r} appears twice (first at "
                    f"line {first_at[demo.demo_id]}); each demo must appear once"
                )
            first_at[demo.demo_id] = lineno

    def frames(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(rgb, depth) of demo i, its frames file resolved against the JSONL file's folder."""
        demo = self[i]
        if demo.frames is None:
            raise ValueError(
                f"{self.path}:{self._index[i][0]}: demo {demo.demo_id!r} has no frames"
            )
        rgb, depth = load_frames(self.path.parent / demo.frames["file"])
        expected = (len(demo.poses), demo.frames["height"], demo.frames["width"])
        if rgb.shape[:3] != expected:  # a stale file from another run or stride
            raise ValueError(
                f"{self.path}:{self._index[i][0]}: demo {demo.demo_id!r} has {expected[0]} poses "
                f"and {expected[1]}x{expected[2]} frames, but {demo.frames['file']} holds "
                f"{rgb.shape[0]} frames of {rgb.shape[1]}x{rgb.shape[2]}"
            )
        return rgb, depth

    def filter(self, predicate: Callable[[Demo], bool]) -> list[Demo]:
        """The demos for which predicate(demo) is true, in file order."""
        return [demo for demo in self if predicate(demo)]


# ---- whole files ---------------------------------------------------------------------------------
def save_demos(
    path: str | Path, demos: Iterable[Demo], frames_root: str | Path | None = None
) -> Path:
    """Write a whole demos file atomically (for cleaned sets); duplicate ids raise.

    `frames_root` is the folder the demos' frames paths are relative to now (the folder of the
    file they came from). When given, each frames path is rewritten relative to `path`'s folder
    so the frames still load from the new file; None keeps the paths as they are.
    """
    path = Path(path)
    seen: set[str] = set()
    lines = []
    for demo in demos:
        if demo.demo_id in seen:
            raise ValueError(f"{path}: demo id {demo.demo_id!r} appears twice")
        seen.add(demo.demo_id)
        if frames_root is not None and demo.frames is not None:
            demo = replace(demo, frames=_rebased_frames(demo, Path(frames_root), path.parent))
        lines.append(demo.to_json_line())
    return write_atomic(path, "".join(lines))


def _rebased_frames(demo: Demo, old_root: Path, new_root: Path) -> dict:
    target = old_root / demo.frames["file"]
    if not target.is_file():
        raise ValueError(f"demo {demo.demo_id!r}: frames file {target} does not exist")
    relative = os.path.relpath(os.path.abspath(target), os.path.abspath(new_root))
    return {**demo.frames, "file": Path(relative).as_posix()}


def load_demos(path: str | Path, errors: str = "raise") -> list[Demo]:
    """Every demo of a JSONL file, parsed (see DemoSet for `errors`)."""
    return list(DemoSet(path, errors=errors))
