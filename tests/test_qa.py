"""QA sample records: round trip, field checks naming file:line:field, the InternVL export check."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from clcot_kit.hcot.qa import (
    Sample,
    check_internvl_record,
    export_internvl,
    load_dataset,
    load_samples,
    save_samples,
)


def _sample(i: int = 0) -> Sample:
    return Sample(
        sample_id=f"train_house_000_0000_s{i:04d}",
        variant="hcot",
        image=f"images/train_house_000_0000/{i:04d}.png",
        target="bed",
        action=2,
        conversation=[
            {"from": "human", "value": "<image>\nFind a bed. Which action?"},
            {"from": "gpt", "value": "turn_left"},
        ],
        confidence=0.84,
        alignment="agree",
        detection_certainty=0.6,
        suggestion="turn_around",
        hallucinated=False,
        correct={"P1": True, "P2": False, "P3": True, "L1": None, "L2": True, "all": False},
        provenance={"scene": "house_000", "demo_id": "train_house_000_0000", "step": i},
    )


def _write_images(root, samples):
    for s in samples:
        (root / s.image).parent.mkdir(parents=True, exist_ok=True)
        (root / s.image).write_bytes(b"png")


def test_round_trip(tmp_path):
    samples = [_sample(0), _sample(3)]
    path = save_samples(tmp_path / "qa" / "hcot" / "hd70k.jsonl", samples)
    assert load_samples(path) == samples
    assert json.loads(path.read_text().splitlines()[0])["schema_version"] == 1


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("action", 7, "field 'action' has 7; expected an id 0..5"),
        ("confidence", 1.2, "field 'confidence' has 1.2; expected a number in"),
        ("alignment", "maybe", "field 'alignment' has 'maybe'; allowed values"),
        ("variant", "cot", "field 'variant' has 'cot'; allowed values"),
        ("correct", {"P1": True}, "field 'correct'"),
        ("conversation", [{"from": "gpt", "value": "x"}, {"from": "gpt", "value": "y"}],
         r"conversation\[0\] must be"),
        ("conversation", [{"from": "human", "value": "no image"}, {"from": "gpt", "value": "y"}],
         "0 <image> placeholders"),
    ],
)  # fmt: skip
def test_bad_lines_name_file_line_and_field(tmp_path, field, value, message):
    path = tmp_path / "bad.jsonl"
    good = _sample().to_dict()
    bad = {**good, field: value}
    path.write_text(json.dumps(good) + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(ValueError, match=rf"bad.jsonl:2: .*{message}"):
        load_samples(path)


def test_not_json_and_missing_fields_are_named(tmp_path):
    path = tmp_path / "bad.jsonl"
    path.write_text("{not json\n")
    with pytest.raises(ValueError, match=r"bad.jsonl:1: not valid JSON"):
        load_samples(path)
    d = _sample().to_dict()
    del d["target"]
    path.write_text(json.dumps(d) + "\n")
    with pytest.raises(ValueError, match=r"bad.jsonl:1: missing field\(s\) \['target'\]"):
        load_samples(path)
    with pytest.raises(ValueError, match="no such QA file"):
        load_samples(tmp_path / "absent.jsonl")


def test_internvl_export_matches_images_and_placeholders(tmp_path):
    root = tmp_path / "qa"
    samples = [_sample(0), _sample(1)]
    _write_images(root, samples)
    out = export_internvl(samples, root / "hcot" / "hd70k.internvl.jsonl", root)
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["id"] for r in records] == [s.sample_id for s in samples]
    assert records[0]["conversations"][0]["value"].startswith("<image>\n")
    assert all((root / r["image"]).exists() for r in records)


def test_load_dataset_filters_by_demo_and_names_unknown_datasets(tmp_path):
    root = tmp_path / "qa"
    other = replace(_sample(5), sample_id="x_s0005", provenance={"scene": "house_001",
                    "demo_id": "x", "step": 5})  # fmt: skip
    save_samples(root / "hcot" / "samples.jsonl", [_sample(0), other])
    (root / "datasets.json").write_text(json.dumps({"hd70k": ["train_house_000_0000", "x"],
                                                    "hd35k": ["x"]}))  # fmt: skip
    assert load_dataset(root, "hcot", "hd35k") == [other]
    assert len(load_dataset(root, "hcot", "hd70k")) == 2
    with pytest.raises(ValueError, match="no dataset 'hd50k'; allowed values: hd70k, hd35k"):
        load_dataset(root, "hcot", "hd50k")


def test_internvl_check_refuses_mismatches(tmp_path):
    record = {"id": "a", "image": ["x.png", "y.png"],
              "conversations": [{"from": "human", "value": "<image>\nhi"}]}  # fmt: skip
    with pytest.raises(ValueError, match="1 <image> placeholders but 2 image"):
        check_internvl_record(record, "f:1")
    record["image"] = "x.png"
    with pytest.raises(ValueError, match="image x.png not found"):
        check_internvl_record(record, "f:1", tmp_path)


def test_a_repeated_sample_id_is_refused_and_nothing_written(tmp_path):
    path = tmp_path / "samples.jsonl"
    with pytest.raises(ValueError, match=r"samples.jsonl: sample id .* appears twice \(record 2\)"):
        save_samples(path, [_sample(0), _sample(0)])
    assert not path.exists()
