"""A stage's manifest: what it read, what it wrote (with checksums), and whether it finished.

Every stage folder (`runs/<preset>/houses/`, `demos/raw/`, `qa/`, ...) holds a `manifest.json`:

    {"stage": "demos", "schema": 1, "complete": true,
     "inputs": {"schema": 1, "preset": {"seed": 0, "demos.train_per_scene": 5, ...},
                "data": {"rooms.csv": "<sha256>", ...}, "upstream": {"houses": "<sha256>"},
                "params": {...}},
     "expected": [["train.jsonl", 20], ...],
     "outputs": {"train.jsonl": {"sha256": "...", "bytes": 1234}, ...}}

No timestamps, host names or pids: the same inputs give the same manifest bytes, so an
upstream manifest's hash is a fingerprint of everything a downstream stage reads.
(clcot_kit.core.stage runs the stages; this module only reads, writes, compares and checks.)
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path

from clcot_kit.core.io import write_atomic

MANIFEST = "manifest.json"
"""The manifest's file name inside a stage folder."""
TEMP_SUFFIXES = (".tmp",)
"""What `write_atomic` leaves behind when killed before its rename (`.<name>.<random>.tmp`)."""


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes (read in 1 MiB blocks: frames files can be large)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def is_temp_file(path: Path) -> bool:
    return path.name.startswith(".") and path.name.endswith(TEMP_SUFFIXES)


def checksums(folder: Path) -> dict[str, dict]:
    """{relative posix path: {"sha256", "bytes"}} of every file under `folder`, sorted, the
    manifest itself and temporary files left out."""
    found = {}
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        for name in sorted(files):
            path = Path(root) / name
            rel = path.relative_to(folder).as_posix()
            if rel == MANIFEST or is_temp_file(path):
                continue
            found[rel] = {"sha256": file_sha256(path), "bytes": path.stat().st_size}
    return found


def remove_temp_files(folder: Path) -> list[Path]:
    """Delete the temporary files an interrupted `write_atomic` left under `folder`."""
    removed = []
    for root, _, files in os.walk(folder):
        for name in files:
            path = Path(root) / name
            if is_temp_file(path):
                path.unlink(missing_ok=True)
                removed.append(path)
    return removed


NOT_AN_INPUT = frozenset({"demos.workers"})
"""Preset fields that change how fast a stage runs, never what it writes (tested: the demos files
are the same for any number of workers), so changing them rebuilds nothing."""


def preset_values(preset, sections: tuple[str, ...]) -> dict:
    """The preset fields a stage uses, flattened to "section.field" keys (plus name and seed), so
    a change is named field by field ("demos.train_per_scene: 5 -> 6")."""
    values = {"name": preset.name, "seed": preset.seed}
    for section in sections:
        config = getattr(preset, section)
        flat = asdict(config) if is_dataclass(config) else {"": config}
        for key, value in flat.items():
            if f"{section}.{key}" not in NOT_AN_INPUT:
                values[f"{section}.{key}"] = json.loads(json.dumps(value, default=str))
    return values


@dataclass
class Manifest:
    """The parsed `manifest.json` of a stage folder (see the module docstring)."""

    stage: str
    """The stage's command name (`demos`, `clean`, ...)."""
    schema: int
    """The stage's output format version: bumped when the files change shape."""
    inputs: dict
    """What the stage read: schema, preset fields, data/ file hashes, upstream manifest hashes."""
    complete: bool = False
    """True once every output is written and checksummed; a staging folder's manifest is not."""
    expected: list = field(default_factory=list)
    """Items a resumable stage will write, [[relative file or folder, count], ...] in the order it
    writes them (a list: JSON objects are written with sorted keys), for progress messages."""
    outputs: dict = field(default_factory=dict)
    """{relative path: {"sha256", "bytes"}} of every output file."""

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1, sort_keys=True) + "\n"

    def write(self, folder: Path) -> Path:
        return write_atomic(folder / MANIFEST, self.to_json())

    @classmethod
    def read(cls, folder: Path) -> Manifest | None:
        """The manifest of `folder`, or None if there is none or it cannot be read (a folder
        written before manifests existed, or a hand-damaged file: either way, not current)."""
        path = folder / MANIFEST
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            optional = {k: d[k] for k in ("complete", "expected", "outputs") if k in d}
            return cls(d["stage"], d["schema"], d["inputs"], **optional)
        except (OSError, ValueError, KeyError, TypeError):
            return None


def manifest_hash(folder: Path) -> str | None:
    """The SHA-256 of a stage folder's manifest file: the fingerprint downstream stages record."""
    path = folder / MANIFEST
    return file_sha256(path) if path.is_file() else None


def verify(folder: Path, manifest: Manifest, display: str) -> list[str]:
    """What is wrong with the outputs a complete manifest lists: missing or changed files, each
    named as `display/<file>` (e.g. "runs/tiny/demos/raw/frames/val/x.npz is corrupted or
    changed"). [] when every file is there with its recorded checksum."""
    problems = []
    for rel, meta in manifest.outputs.items():
        path = folder / rel
        if not path.is_file():
            problems.append(f"{display}/{rel} is missing")
        elif path.stat().st_size != meta["bytes"] or file_sha256(path) != meta["sha256"]:
            problems.append(f"{display}/{rel} is corrupted or changed since it was written")
    return problems


def describe_changes(old: dict, new: dict, verb: str) -> list[str]:
    """Human-readable differences between two `inputs` dicts, e.g. "data/rooms.csv changed since
    demos were collected", "preset field demos.train_per_scene changed (5 -> 6)"."""
    changes = []
    if old.get("schema") != new.get("schema"):
        changes.append(f"the output format changed (schema {old.get('schema')} -> "
                       f"{new.get('schema')})")  # fmt: skip
    if old.get("world") != new.get("world"):
        # manifests written before the world had a version recorded none: that world was 1
        changes.append(f"the simulated world changed (version {old.get('world', 1)} -> "
                       f"{new.get('world')})")  # fmt: skip
    for kind, label in (("data", "data/{} changed"), ("upstream", "the {} stage's output changed")):
        a, b = old.get(kind, {}), new.get(kind, {})
        changes += [label.format(k) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    for kind, label in (("preset", "preset field"), ("params", "option")):
        a, b = old.get(kind, {}), new.get(kind, {})
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                changes.append(f"{label} {k} changed ({_short(a.get(k))} -> {_short(b.get(k))})")
    return [f"{c} since {verb}" for c in changes]


def _short(value: object) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 40 else text[:37] + "..."
