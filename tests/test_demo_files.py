"""Demonstration files: frames, the resumable writer, the lazy reader, their errors."""

from __future__ import annotations

import json
import time
import warnings
import zipfile
from dataclasses import replace

import numpy as np
import pytest
from test_demos import frame_arrays, make_demo, write_demo_with_frames

from clcot_kit.demos import record as demos_module
from clcot_kit.demos.files import (
    DemoSet,
    DemoWriter,
    load_demos,
    load_frames,
    save_demos,
    save_frames,
)


def test_frames_round_trip_within_a_millimetre(tmp_path):
    rgb, depth = frame_arrays()
    path = save_frames(tmp_path / "f.npz", rgb, depth)
    rgb2, depth2 = load_frames(path)
    assert rgb2.dtype == np.uint8 and depth2.dtype == np.float32
    np.testing.assert_array_equal(rgb2, rgb)
    assert np.abs(depth2 - depth).max() <= 0.0005 + 1e-6
    assert set(np.load(path).files) == {"rgb", "depth_mm"}  # an ordinary npz


def test_frames_bytes_are_deterministic(tmp_path, monkeypatch):
    rgb, depth = frame_arrays()
    first = save_frames(tmp_path / "a.npz", rgb, depth).read_bytes()
    # a later wall-clock time must not reach the file
    monkeypatch.setattr(time, "time", lambda: 2_000_000_000.0)
    later = time.struct_time((2033, 5, 18, 3, 33, 20, 2, 138, 0))
    monkeypatch.setattr(time, "localtime", lambda *a: later)
    second = save_frames(tmp_path / "b.npz", rgb.copy(), depth.copy()).read_bytes()
    assert first == second
    other = save_frames(tmp_path / "c.npz", rgb[::-1].copy(), depth).read_bytes()
    assert other != first


def test_frames_shape_errors(tmp_path):
    rgb, depth = frame_arrays()
    with pytest.raises(ValueError, match="rgb must be"):
        save_frames(tmp_path / "f.npz", rgb.astype(np.float32), depth)
    with pytest.raises(ValueError, match="depth must be"):
        save_frames(tmp_path / "f.npz", rgb, depth[:2])
    assert not (tmp_path / "f.npz").exists()


@pytest.mark.parametrize("damage", ["truncate", "flip", "missing", "garbage"])
def test_damaged_frames_name_the_file_and_others_still_load(tmp_path, damage):
    good = save_frames(tmp_path / "good.npz", *frame_arrays(1))
    bad = save_frames(tmp_path / "bad.npz", *frame_arrays(2))
    data = bytearray(bad.read_bytes())
    if damage == "truncate":
        bad.write_bytes(bytes(data[: len(data) // 2]))
    elif damage == "flip":
        with zipfile.ZipFile(bad) as z:
            info = z.getinfo("rgb.npy")
        start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 40
        data[start : start + 8] = bytes(255 - b for b in data[start : start + 8])
        bad.write_bytes(bytes(data))
    elif damage == "missing":
        bad.unlink()
    else:
        bad.write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match=r"frames file .*bad\.npz"):
        load_frames(bad)
    np.testing.assert_array_equal(load_frames(good)[0], frame_arrays(1)[0])


# ---- writer and lazy reader ----------------------------------------------------------------------
def test_writer_and_demoset_round_trip(tmp_path):
    path = tmp_path / "demos.jsonl"
    written = [write_demo_with_frames(tmp_path, k) for k in range(3)]
    with DemoWriter(path) as writer:
        for demo in written:
            writer.append(demo)
    ds = DemoSet(path)
    assert len(ds) == 3 and list(ds) == written and ds[1] == written[1]
    assert ds.ids() == [d.demo_id for d in written]
    assert [d.seed for d in ds.filter(lambda d: d.seed >= 1)] == [1, 2]
    rgb, depth = ds.frames(2)
    np.testing.assert_array_equal(rgb, frame_arrays(2)[0])
    # resuming sees what is done and appends after it
    with DemoWriter(path) as writer:
        assert writer.done_ids == {d.demo_id for d in written}
        with pytest.raises(ValueError, match="already in the file"):
            writer.append(written[0])
        writer.append(make_demo(9))
    assert load_demos(path)[-1] == make_demo(9)


def test_writer_refuses_a_demo_whose_frames_are_missing(tmp_path):
    demo = make_demo(frames={"file": "frames/none.npz", "count": 1, "height": 8, "width": 10})
    with DemoWriter(tmp_path / "d.jsonl") as writer:
        with pytest.raises(ValueError, match="save the frames before"):
            writer.append(demo)
    assert (tmp_path / "d.jsonl").read_text() == ""


def test_truncated_last_line_is_repaired_by_writer_and_skipped_by_reader(tmp_path):
    path = tmp_path / "demos.jsonl"
    lines = [make_demo(k).to_json_line() for k in range(3)]
    path.write_text("".join(lines) + lines[0][: len(lines[0]) // 2])  # a crash mid-write
    with pytest.raises(ValueError, match=r"demos.jsonl:4: line is truncated"):
        list(DemoSet(path))
    with pytest.warns(UserWarning, match=r"demos.jsonl:4"):
        ds = DemoSet(path, errors="skip")
        assert [d.seed for d in ds] == [0, 1, 2]
    assert len(ds.bad_lines) == 1 and "demos.jsonl:4" in ds.bad_lines[0]
    with pytest.warns(UserWarning, match=r"demos.jsonl:4: removed a partial line"):
        writer = DemoWriter(path)
    with writer:
        assert writer.done_ids == {make_demo(k).demo_id for k in range(3)}
        writer.append(make_demo(3))
    assert path.read_text() == "".join(lines) + make_demo(3).to_json_line()


def test_corrupted_middle_line_names_line_and_field(tmp_path):
    path = tmp_path / "demos.jsonl"
    d = make_demo(1).to_dict()
    d["actions"][0] = 9
    path.write_text(
        make_demo(0).to_json_line() + json.dumps(d) + "\n" + make_demo(2).to_json_line()
    )
    ds = DemoSet(path)
    assert ds[0] == make_demo(0)
    with pytest.raises(ValueError, match=r"demos.jsonl:2: field 'actions' has \[9\]"):
        ds[1]
    with pytest.warns(UserWarning, match="demos.jsonl:2"):
        assert [x.seed for x in DemoSet(path, errors="skip")] == [0, 2]
    # the writer repairs only a crash's last line; broken JSON mid-file is reported, not dropped
    text = path.read_text().splitlines(keepends=True)
    path.write_text(text[0] + text[1][:40] + "\n" + text[2])
    with pytest.raises(ValueError, match=r"demos.jsonl:2: not valid JSON.*only the last line"):
        DemoWriter(path)
    with pytest.raises(ValueError, match=r"demos.jsonl:2: not valid JSON"):
        load_demos(path)


def test_missing_file_and_bad_errors_argument(tmp_path):
    with pytest.raises(ValueError, match=r"demos file .*nope.jsonl does not exist"):
        DemoSet(tmp_path / "nope.jsonl")
    (tmp_path / "d.jsonl").write_text("")
    with pytest.raises(ValueError, match="allowed values are 'raise', 'skip'"):
        DemoSet(tmp_path / "d.jsonl", errors="ignore")


def test_save_demos_elsewhere_keeps_frames_loadable(tmp_path):
    raw_dir = tmp_path / "raw"
    path = raw_dir / "demos.jsonl"
    with DemoWriter(path) as writer:
        for k in range(2):
            writer.append(write_demo_with_frames(raw_dir, k))
    kept = DemoSet(path).filter(lambda d: d.seed == 1)
    out = save_demos(tmp_path / "clean" / "sub" / "demos.jsonl", kept, frames_root=raw_dir)
    assert DemoSet(out)[0].frames["file"] == "../../raw/frames/train/demo_1.npz"
    np.testing.assert_array_equal(DemoSet(out).frames(0)[0], frame_arrays(1)[0])
    same = save_demos(raw_dir / "clean.jsonl", kept)  # same folder: paths unchanged
    np.testing.assert_array_equal(DemoSet(same).frames(0)[0], frame_arrays(1)[0])
    with pytest.raises(ValueError, match="appears twice"):
        save_demos(tmp_path / "dup.jsonl", kept + kept)


def test_save_demos_is_byte_identical(tmp_path):
    demos = [make_demo(k) for k in range(3)]
    a = save_demos(tmp_path / "a.jsonl", demos).read_bytes()
    b = save_demos(tmp_path / "b.jsonl", [replace(d) for d in demos]).read_bytes()
    assert a == b and a.count(b"\n") == 3


def test_demoset_opens_lazily(tmp_path, monkeypatch):
    line = make_demo(0, n_steps=50).to_json_line()
    path = tmp_path / "big.jsonl"
    path.write_text("".join(line.replace("_0000", f"_{k:04d}") for k in range(2000)))
    calls = []
    original = demos_module.Demo.from_dict.__func__
    monkeypatch.setattr(
        demos_module.Demo,
        "from_dict",
        classmethod(lambda cls, d, where="demo": calls.append(where) or original(cls, d, where)),
    )
    ds = DemoSet(path)
    assert len(ds) == 2000 and calls == []
    assert ds[1999].demo_id == "train_house_003_1999"
    assert calls == [f"{path}:2000"]


def test_no_warnings_on_a_clean_file(tmp_path):
    path = save_demos(tmp_path / "d.jsonl", [make_demo(0)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with DemoWriter(path):
            pass
        assert len(list(DemoSet(path, errors="skip"))) == 1
