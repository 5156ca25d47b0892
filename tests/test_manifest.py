"""Stage manifests (clcot_kit.core.manifest): checksums, verification, and naming what changed.

These are what decide whether a stage is skipped, rebuilt or refused, so each message is checked
word for word: a user reads it to know which file or setting to look at.
"""

from __future__ import annotations

import hashlib
import json

from clcot_kit.core.config import get_preset
from clcot_kit.core.manifest import (
    MANIFEST,
    Manifest,
    checksums,
    describe_changes,
    file_sha256,
    manifest_hash,
    preset_values,
    remove_temp_files,
    verify,
)


def write(folder, files: dict[str, bytes]) -> None:
    for rel, data in files.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(data)


def test_file_sha256_reads_past_the_first_block(tmp_path):
    data = bytes(range(256)) * 9000  # 2.3 MB: more than two 1 MiB blocks
    (tmp_path / "frames.npz").write_bytes(data)
    assert file_sha256(tmp_path / "frames.npz") == hashlib.sha256(data).hexdigest()


def test_checksums_list_every_output_but_the_manifest_and_temporary_files(tmp_path):
    write(tmp_path, {"b.jsonl": b"2\n", "frames/val/x.npz": b"xyz", "a.md": b"",
                     MANIFEST: b"{}", "frames/.x.npz.k3j2.tmp": b"half"})  # fmt: skip
    found = checksums(tmp_path)
    assert list(found) == ["a.md", "b.jsonl", "frames/val/x.npz"]
    assert found["frames/val/x.npz"] == {"sha256": hashlib.sha256(b"xyz").hexdigest(), "bytes": 3}
    assert found["a.md"]["bytes"] == 0


def test_remove_temp_files_removes_only_what_write_atomic_leaves(tmp_path):
    write(tmp_path, {"sub/.train.jsonl.ab12.tmp": b"", "sub/notes.tmp": b"", ".lock": b""})
    removed = remove_temp_files(tmp_path)
    assert removed == [tmp_path / "sub" / ".train.jsonl.ab12.tmp"]
    assert sorted(p.name for p in tmp_path.rglob("*")) == [".lock", "notes.tmp", "sub"]


def test_verify_names_each_missing_and_changed_file(tmp_path):
    write(tmp_path, {"train.jsonl": b"line\n", "frames/val/x.npz": b"0123456789", "kept.md": b"k"})
    manifest = Manifest("demos", 2, {}, complete=True, outputs=checksums(tmp_path))
    assert verify(tmp_path, manifest, "runs/tiny/demos/raw") == []
    (tmp_path / "train.jsonl").unlink()
    (tmp_path / "frames/val/x.npz").write_bytes(b"0123456780")  # same size, one byte changed
    assert verify(tmp_path, manifest, "runs/tiny/demos/raw") == [
        "runs/tiny/demos/raw/train.jsonl is missing",
        "runs/tiny/demos/raw/frames/val/x.npz is corrupted or changed since it was written",
    ]


def inputs(**changes) -> dict:
    base = {
        "schema": 2,
        "preset": {"name": "tiny", "seed": 0, "demos.train_per_scene": 5},
        "data": {"rooms.csv": "aa", "categories.csv": "bb"},
        "upstream": {"demos": "cc"},
        "params": {"variants": ["hcot"]},
    }
    return {**base, **changes}


def test_describe_changes_names_data_files_preset_fields_upstream_and_options():
    verb = "demos were collected"
    assert describe_changes(inputs(), inputs(), verb) == []
    new = inputs(
        data={"rooms.csv": "a2", "categories.csv": "bb", "extra.csv": "dd"},
        preset={"name": "tiny", "seed": 0, "demos.train_per_scene": 6},
        upstream={"demos": "c2"},
        params={"variants": ["hcot", "pure_text"]},
    )
    assert describe_changes(inputs(), new, verb) == [
        "data/extra.csv changed since demos were collected",
        "data/rooms.csv changed since demos were collected",
        "the demos stage's output changed since demos were collected",
        "preset field demos.train_per_scene changed (5 -> 6) since demos were collected",
        'option variants changed (["hcot"] -> ["hcot", "pure_text"]) since demos were collected',
    ]


def test_describe_changes_names_a_new_output_format_and_shortens_long_values():
    old, new = inputs(schema=1), inputs(params={"variants": ["a" * 60]})
    assert describe_changes(old, inputs(), "x") == [
        "the output format changed (schema 1 -> 2) since x"
    ]
    (change,) = describe_changes(inputs(), new, "x")
    assert change == f'option variants changed (["hcot"] -> ["{"a" * 35}...) since x'


def test_preset_values_are_flat_json_fields_of_the_named_sections():
    preset = get_preset("tiny")
    values = preset_values(preset, ("demos", "camera"))
    assert values["name"] == "tiny" and values["seed"] == 0
    assert values["demos.train_per_scene"] == 5
    assert values["camera.height"] == 64
    assert not any(k.startswith(("cleaning.", "house.")) for k in values)
    assert json.loads(json.dumps(values)) == values  # what the manifest stores and compares


def test_manifest_round_trips_and_its_bytes_depend_only_on_its_content(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    manifest = Manifest("demos", 2, inputs(), complete=True, expected=[["val.jsonl", 10]],
                        outputs={"val.jsonl": {"sha256": "ee", "bytes": 7}})  # fmt: skip
    manifest.write(a)
    Manifest("demos", 2, inputs(), True, [["val.jsonl", 10]], dict(manifest.outputs)).write(b)
    assert Manifest.read(a) == manifest
    assert (a / MANIFEST).read_bytes() == (b / MANIFEST).read_bytes()
    assert manifest_hash(a) == manifest_hash(b) == file_sha256(a / MANIFEST)
    manifest.complete = False
    manifest.write(b)
    assert manifest_hash(b) != manifest_hash(a)


def test_an_absent_or_unreadable_manifest_reads_as_none(tmp_path):
    assert Manifest.read(tmp_path) is None and manifest_hash(tmp_path) is None
    (tmp_path / MANIFEST).write_text('{"stage": "demos", "schema"', encoding="utf-8")
    assert Manifest.read(tmp_path) is None
    (tmp_path / MANIFEST).write_text('{"stage": "demos"}', encoding="utf-8")
    assert Manifest.read(tmp_path) is None
    (tmp_path / MANIFEST).write_text('{"stage": "x", "schema": 1, "inputs": {}}', encoding="utf-8")
    assert Manifest.read(tmp_path) == Manifest("x", 1, {}, complete=False, expected=[], outputs={})


def test_simulated_stages_record_the_world_version_and_a_bump_is_named(tmp_path):
    from clcot_kit.core import stage

    preset = get_preset("tiny")
    houses = stage.stage_inputs(stage.STAGES["houses"], preset, tmp_path)
    export = stage.stage_inputs(stage.STAGES["export"], preset, tmp_path, {"variant": "hcot"})
    assert houses["world"] == stage.WORLD_VERSION and "world" not in export  # export reads qa/
    bumped = {**houses, "world": stage.WORLD_VERSION + 1}
    v = stage.WORLD_VERSION
    assert describe_changes(houses, bumped, "houses were built") == [
        f"the simulated world changed (version {v} -> {v + 1}) since houses were built"
    ]
