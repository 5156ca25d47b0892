"""QA samples: the record one annotated step becomes, its files, and the InternVL export.

A *sample* is one step of a cleaned demonstration turned into a multi-turn conversation (the
variant's template, clcot_kit.hcot.prompts) about that step's frame, ending with the human's action,
plus what the closed loop needs (confidence, alignment) and what the simulator knows (whether each
round's answer was right). One JSON line per sample; the frame is a PNG beside it.

Files under runs/<preset>/qa/:
    images/<demo_id>/<step>.png        the frame at the step's pose (shared by every variant)
    datasets.json                      dataset name (hd70k, hd35k_c16, ...) -> its demo ids
    <variant>/samples.jsonl            the kit's samples of every annotated demo, once each;
                                       "image" is relative to the qa folder
    <variant>/<dataset>.internvl.jsonl a dataset's conversations in InternVL's chat format
    <variant>/summary.json             per dataset: counts, per-round errors, confidence statistics
    manifest.json                      the annotate stage's manifest (clcot_kit.core.stage)

`python -m clcot_kit export` writes other datasets to runs/<preset>/exports/<variant>-<dataset>/.

The cleaned datasets overlap (HD-35k's demos are mostly HD-70k's), so samples are stored once and a
dataset is a list of demo ids: `load_dataset(qa_root, variant, dataset)` reads one.

`Sample.from_dict` checks every field and names the file, line and field of a bad value.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from clcot_kit.core.actions import ACTION_NAMES
from clcot_kit.core.io import write_atomic
from clcot_kit.core.records import check_unique_ids
from clcot_kit.core.runs import command_for_folder
from clcot_kit.demos.record import _short  # the same shortened repr in every file-checking message
from clcot_kit.hcot.confidence import ALIGNMENTS
from clcot_kit.hcot.prompts import variant_names

QA_SCHEMA_VERSION = 1
CORRECT_KEYS = ("P1", "P2", "P3", "L1", "L2", "all")
WRONG_KINDS = ("P1", "P2", "P3", "L1", "L2", "hallucinated", "any")
"""The senses in which a sample can be wrong: a round's answer, a hallucinated L2, or any round."""


@dataclass
class Sample:
    sample_id: str
    """`<demo_id>_s<step>`, unique within a dataset."""
    variant: str
    """The conversation's variant: a file of data/prompts (prompts.variant_names())."""
    image: str
    """PNG path relative to the qa folder (runs/<preset>/qa)."""
    target: str
    """The episode's goal category."""
    action: int
    """The human's action at this step (Habitat's ids), the training label."""
    conversation: list[dict]
    """[{"from": "human"|"gpt", "value": str}, ...]; the first question holds one <image>."""
    confidence: float
    """c in [0, 1] (clcot_kit.hcot.confidence)."""
    alignment: str
    """agree, compatible or contradict: the parsed suggestion against the human's action."""
    detection_certainty: float
    """The lowest P1 detection confidence (or the empty-view certainty;
    clcot_kit.hcot.confidence)."""
    suggestion: str
    """The suggestion kind parsed from the L2 answer ("" if none parsed)."""
    hallucinated: bool
    """True when the L2 answer was a planner hallucination (the simulator knows)."""
    correct: dict
    """Per round (P1, P2, P3, L1, L2) true/false/null against the simulator's truth; "all" is true
    when no round is false."""
    provenance: dict
    """scene, demo_id, episode_id, step, demonstrator, pose [x, y, heading, pitch] (which
    answerer wrote each round is in the variant's summary.json)."""

    def to_dict(self) -> dict:
        return {"schema_version": QA_SCHEMA_VERSION, **asdict(self)}

    def to_json_line(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, allow_nan=False) + "\n"

    @classmethod
    def from_dict(
        cls, d: object, where: str = "sample", variants: tuple[str, ...] | None = None
    ) -> Sample:
        """Check and build a sample; `variants` are the allowed variant names (default
        prompts.variant_names(), passed in by a loader that checks many lines)."""
        if not isinstance(d, dict):
            raise ValueError(f"{where}: expected a JSON object, got {type(d).__name__}")
        if d.get("schema_version") != QA_SCHEMA_VERSION:
            raise ValueError(
                f"{where}: field 'schema_version' is {d.get('schema_version')!r}; "
                f"supported: {QA_SCHEMA_VERSION}"
            )
        names = [k for k in cls.__dataclass_fields__]
        missing = [k for k in names if k not in d]
        if missing:
            raise ValueError(f"{where}: missing field(s) {missing}")
        for name, check, allowed in _FIELD_CHECKS:
            if not check(d[name]):
                raise ValueError(f"{where}: field '{name}' has {_short(d[name])}; {allowed}")
        variants = variant_names() if variants is None else variants
        if d["variant"] not in variants:
            raise ValueError(
                f"{where}: field 'variant' has {_short(d['variant'])}; "
                f"allowed values: {', '.join(variants)}"
            )
        _check_conversation(d["conversation"], where)
        return cls(**{k: d[k] for k in names})


def _is_fraction(v: object) -> bool:
    return type(v) in (int, float) and math.isfinite(v) and 0 <= v <= 1


def _is_name(v: object) -> bool:
    return isinstance(v, str) and v != ""


_FIELD_CHECKS = [
    ("sample_id", _is_name, "expected a non-empty string"),
    ("variant", _is_name, "expected a variant name"),
    ("image", lambda v: _is_name(v) and v.endswith(".png"), "expected a .png path"),
    ("target", _is_name, "expected a category name"),
    ("action", lambda v: type(v) is int and 0 <= v < len(ACTION_NAMES), "expected an id 0..5"),
    ("conversation", lambda v: isinstance(v, list) and len(v) >= 2, "expected >= 2 turns"),
    ("confidence", _is_fraction, "expected a number in [0, 1]"),
    ("alignment", lambda v: v in ALIGNMENTS, f"allowed values: {', '.join(ALIGNMENTS)}"),
    ("detection_certainty", _is_fraction, "expected a number in [0, 1]"),
    ("suggestion", lambda v: isinstance(v, str), "expected a string"),
    ("hallucinated", lambda v: isinstance(v, bool), "expected true or false"),
    (
        "correct",
        lambda v: isinstance(v, dict) and set(v) == set(CORRECT_KEYS)
        and all(x in (True, False, None) for x in v.values()),
        f"expected true/false/null for each of {CORRECT_KEYS}",
    ),
    ("provenance", lambda v: isinstance(v, dict) and {"scene", "demo_id", "step"} <= set(v),
     "expected an object with scene, demo_id, step"),
]  # fmt: skip


def _check_conversation(turns: list, where: str) -> None:
    for i, turn in enumerate(turns):
        expected = "human" if i % 2 == 0 else "gpt"
        if not (isinstance(turn, dict) and turn.get("from") == expected
                and isinstance(turn.get("value"), str)):  # fmt: skip
            raise ValueError(
                f"{where}: conversation[{i}] must be {{'from': '{expected}', 'value': str}}, "
                f"got {_short(turn)}"
            )
    images = sum(t["value"].count("<image>") for t in turns)
    if images != 1:
        raise ValueError(f"{where}: conversation has {images} <image> placeholders; expected 1")


def error_rates(flags: list[dict]) -> dict[str, float | None]:
    """Round (P1..L2, all) -> share of wrong answers among the graded ones, from per-sample
    `correct` dicts (a Sample's or a StepNotes'); None where nothing was graded."""
    rates = {}
    for r in CORRECT_KEYS:
        graded = [f[r] for f in flags if f[r] is not None]
        rates[r] = round(1.0 - sum(graded) / len(graded), 4) if graded else None
    return rates


def wrong_mask(samples: list[Sample], kind: str) -> np.ndarray:
    """(n,) bool: which samples are wrong in the sense `kind` (WRONG_KINDS); an ungraded round
    (null) counts as not wrong."""
    if kind == "any":
        return np.array([not s.correct["all"] for s in samples], bool)
    if kind == "hallucinated":
        return np.array([s.hallucinated for s in samples], bool)
    if kind not in WRONG_KINDS:
        raise ValueError(
            f"unknown kind of wrong {kind!r}; allowed values: {', '.join(WRONG_KINDS)}"
        )
    return np.array([s.correct[kind] is False for s in samples], bool)


# ---- files -----------------------------------------------------------------------------------
def save_samples(path: str | Path, samples: list[Sample]) -> Path:
    """Write samples as JSON Lines (atomically: a temp file, then a rename); a sample id that
    appears twice raises."""
    check_unique_ids([s.sample_id for s in samples], f"{path}: sample")
    return write_atomic(Path(path), "".join(s.to_json_line() for s in samples))


def load_samples(path: str | Path, demo_ids: set[str] | None = None) -> list[Sample]:
    """Read and check a samples file (only the demos in `demo_ids`, if given); a bad line raises
    naming the file, line and field."""
    path = Path(path)
    if not path.exists():
        hint = command_for_folder("annotate", path.parent.parent.parent)  # runs/<p>/qa/<v>/x
        raise ValueError(f"{path}: no such QA file (run `{hint}` first)")
    samples, variants = [], variant_names()
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, 1):
            where = f"{path}:{lineno}"
            try:
                record = json.loads(line)
            except json.JSONDecodeError as err:
                raise ValueError(f"{where}: not valid JSON ({err.msg})") from None
            sample = Sample.from_dict(record, where, variants)
            if demo_ids is None or sample.provenance["demo_id"] in demo_ids:
                samples.append(sample)
    return samples


def load_dataset(qa_root: str | Path, variant: str, dataset: str) -> list[Sample]:
    """The samples of one dataset (qa/datasets.json names its demos) in one variant."""
    qa_root = Path(qa_root)
    index = qa_root / "datasets.json"
    if not index.exists():
        hint = command_for_folder("annotate", qa_root.parent)
        raise ValueError(f"{index}: no QA datasets here (run `{hint}` first)")
    datasets = json.loads(index.read_text())
    if dataset not in datasets:
        raise ValueError(f"{index}: no dataset {dataset!r}; allowed values: {', '.join(datasets)}")
    return load_samples(qa_root / variant / "samples.jsonl", set(datasets[dataset]))


def to_internvl(sample: Sample) -> dict:
    """InternVL chat record {"id", "image", "conversations"} (LLaVA's record shape too)."""
    return {"id": sample.sample_id, "image": sample.image, "conversations": sample.conversation}


def export_internvl(samples: list[Sample], out_path: str | Path, qa_root: str | Path) -> Path:
    """Write samples as InternVL chat JSONL and check it: every record's number of <image>
    placeholders equals its number of images, and every image exists under `qa_root` (the folder
    image paths are relative to: give it to InternVL as the data root)."""
    out_path, qa_root = Path(out_path), Path(qa_root)
    records = [to_internvl(s) for s in samples]
    for i, record in enumerate(records, 1):
        check_internvl_record(record, f"{out_path}:{i}", qa_root)
    text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in records)
    return write_atomic(out_path, text)


def check_internvl_record(record: dict, where: str, image_root: Path | None = None) -> None:
    images = record.get("image")
    images = [] if images is None else [images] if isinstance(images, str) else list(images)
    turns = record.get("conversations") or []
    placeholders = sum(t.get("value", "").count("<image>") for t in turns)
    if placeholders != len(images):
        raise ValueError(f"{where}: {placeholders} <image> placeholders but {len(images)} image(s)")
    if image_root is not None:
        for image in images:
            if not (image_root / image).exists():
                raise ValueError(f"{where}: image {image} not found under {image_root}")
