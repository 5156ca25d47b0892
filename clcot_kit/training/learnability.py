"""How learnable is the training label from what the policy can see (issue 12, section 0)?

The label of a QA sample is the human-like searcher's action at that step. The searcher acts on
its own memory (its map, its look-around phase, the frontier it chose), which no single frame
shows, so a policy trained on (frame, target) -> action may learn little more than "mostly
forward". This module builds the study table and the measurements that say how much each extra
input recovers, per action class, on held-out *scenes* (never a split by sample: neighbouring
steps of one demonstration look alike, and would leak across a split by sample):

- the table (`load_table`): per annotated sample its frame (RGB, block-averaged to `size` px, as
  the closed-loop policy will see it), target id, the demonstration's last `k` actions (padded
  with `NONE` before the episode starts), the frames of the last `k` steps (padded with a black
  frame), and the chain (the hcot answers before the action, as word ids);
- the baselines: majority class and a lookup table on the last k actions (`LookupBaseline`);
- the per-class report (`class_report`): accuracy with a demo-resampling interval, per-class
  recall and precision, the 6x6 confusion matrix, the majority baseline;
- its pictures are in training.plots (`plot_confusions`, `plot_accuracy`).

The classifiers, the closed-loop policies and their evaluation are in
`clcot_kit.training.learnability_models`.
"""

from __future__ import annotations

import functools
import hashlib
import io
import re
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from clcot_kit.core import layout
from clcot_kit.core.actions import MOVE_FORWARD, N_ACTIONS
from clcot_kit.core.config import CameraConfig
from clcot_kit.core.io import write_atomic
from clcot_kit.demos.files import DemoSet
from clcot_kit.hcot.qa import Sample, load_dataset

NONE = N_ACTIONS
"""The action token for "before the episode started" (history padding): id 6."""
K_MAX = 8
"""History length stored in the table; models use the first k <= K_MAX columns."""
DEFAULT_SIZE = 32
"""Frame side after block averaging (128 -> 32): small enough that a CNN trains in a minute on
one core, large enough that walls, doors and big furniture stay visible."""
_WORD = re.compile(r"[a-z_]+|\d+(?:\.\d+)?")


# ---- the table ---------------------------------------------------------------------------------
@dataclass
class StudyTable:
    """One row per annotated sample; `frames` is shared, rows index into it."""

    frames: np.ndarray
    """(M + 1, C, S, S) uint8: every step's downsampled frame (C = 3, RGB; or 4, RGB and depth,
    `observed_frames`); the last row is the black pad."""
    frame_index: np.ndarray
    """(N, 1 + K_MAX) int64: row of `frames` at step, step-1, ..., step-K_MAX (pad row before 0)."""
    prev_actions: np.ndarray
    """(N, K_MAX) int64: actions at step-1, ..., step-K_MAX (`NONE` before the episode start)."""
    targets: np.ndarray
    """(N,) int64 category id (`layout.category_id`), as the env's `objectgoal` gives it."""
    labels: np.ndarray
    """(N,) int64: the searcher's action at the step, the training label."""
    scenes: np.ndarray
    """(N,) str scene id, for the split by scene."""
    demo_ids: np.ndarray
    """(N,) str demo id, for the interval (resampling demos, not correlated steps)."""
    steps: np.ndarray
    """(N,) int64 step index within the demo."""
    chain: list[list[int]]
    """Per row, the word ids of the hcot answers before the action (see `vocab`)."""
    vocab: list[str]
    """Chain words (sorted; built from every row's words, no labels involved)."""

    def __len__(self) -> int:
        return len(self.labels)

    def take(self, rows: np.ndarray) -> StudyTable:
        """A table of the given rows (sharing `frames` and `vocab`)."""
        rows = np.asarray(rows, dtype=np.int64)
        arrays = {
            name: getattr(self, name)[rows]
            for name in ("frame_index", "prev_actions", "targets", "labels", "scenes")
        }
        arrays |= {"demo_ids": self.demo_ids[rows], "steps": self.steps[rows]}
        return replace(self, chain=[self.chain[i] for i in rows], **arrays)

    def chain_bags(self) -> np.ndarray:
        """(N, V) float32: which chain words each row's chain holds (a bag of words, 0/1)."""
        bags = np.zeros((len(self), len(self.vocab)), np.float32)
        for i, ids in enumerate(self.chain):
            bags[i, ids] = 1.0
        return bags


def downsample(rgb: np.ndarray, size: int = DEFAULT_SIZE) -> np.ndarray:
    """(..., H, W, 3) uint8 -> (..., 3, size, size) uint8 by block averaging (H, W multiples of
    size). The one function both the table and the closed-loop policy use, so they see alike.

    Written as two matrix products (rows, then columns): 3x faster than numpy's multi-axis mean
    on one frame, which matters at every closed-loop step. With power-of-two blocks (128 -> 32)
    every partial sum is a multiple of 1/16 below 2**12, so float32 is exact: the rounded block
    mean, bit for bit."""
    *_, h, w, _ = rgb.shape
    if h % size or w % size:
        raise ValueError(f"frame {h}x{w} is not a multiple of {size}")
    x = np.moveaxis(rgb, -1, -3).astype(np.float32)
    return np.rint(_block_mean(h, size) @ x @ _block_mean(w, size).T).astype(np.uint8)


DEPTH_RANGE = CameraConfig.max_depth
"""Depth as a byte is depth / DEPTH_RANGE * 255, clipped (5 m, the camera's default range)."""


def observed_frames(observations: list[dict], size: int, depth: bool) -> np.ndarray:
    """(B, 3 or 4, size, size) uint8 of observations: the downsampled `rgb`, and with `depth`
    a fourth channel, the block-mean depth as a byte (`DEPTH_RANGE`). The table's rows and the
    closed-loop policy both come through here (through `downsample` for the colour)."""
    rgb = downsample(np.stack([o["rgb"] for o in observations]), size)
    if not depth:
        return rgb
    metres = np.moveaxis(np.stack([o["depth"] for o in observations]), -1, -3)  # (B, 1, H, W)
    h, w = metres.shape[-2:]
    mean = _block_mean(h, size) @ metres.astype(np.float32) @ _block_mean(w, size).T
    byte = np.rint(np.clip(mean / DEPTH_RANGE, 0.0, 1.0) * 255).astype(np.uint8)
    return np.concatenate([rgb, byte], axis=1)


@functools.lru_cache(maxsize=8)
def _block_mean(n: int, size: int) -> np.ndarray:
    """(size, n) matrix averaging consecutive blocks of n // size entries."""
    block = n // size
    return np.kron(np.eye(size, dtype=np.float32), np.full((1, block), 1 / block, np.float32))


def chain_words(sample: Sample) -> list[str]:
    """The words of the gpt answers before the last one (the last answer *is* the action)."""
    answers = [t["value"] for t in sample.conversation if t["from"] == "gpt"][:-1]
    return _WORD.findall(" ".join(answers).lower())


def history(actions: list[int], step: int, k: int = K_MAX) -> list[int]:
    """The actions at step-1, ..., step-k of a demo, `NONE` where the episode had not started."""
    return [actions[step - j] if step - j >= 0 else NONE for j in range(1, k + 1)]


def frame_history(offset: int, step: int, pad: int, k: int = K_MAX) -> list[int]:
    """Rows of the frames array for step, step-1, ..., step-k of a demo starting at `offset`."""
    return [offset + step - j if step - j >= 0 else pad for j in range(0, k + 1)]


def demo_frames(demos_path: Path, demo_ids: list[str], size: int, cache: Path | None):
    """(frames (M + 1, 3, S, S) with the pad row last, {demo_id: first row}, {demo_id: actions}).

    Decompressing every demo's frames takes ~20 s on `small`; the downsampled frames are cached
    as one .npz under `cache` (named by the demos file's hash, so new demos never reuse it)."""
    ds = DemoSet(demos_path)
    demos = {d.demo_id: d for d in ds}
    missing = sorted(set(demo_ids) - set(demos))
    if missing:
        raise ValueError(f"{demos_path}: no demos {missing[:3]} (of {len(missing)}) of the QA data")
    actions = {i: list(demos[i].actions) for i in demo_ids}
    digest = hashlib.sha256(demos_path.read_bytes() + ",".join(demo_ids).encode()).hexdigest()
    path = None if cache is None else cache / f"frames{size}_{digest[:16]}.npz"
    if path is not None and path.is_file():
        with np.load(path) as z:
            return z["frames"], dict(zip(demo_ids, z["offsets"].tolist(), strict=True)), actions
    where = {demo_id: i for i, demo_id in enumerate(demos)}
    chunks, offsets, row = [], [], 0
    for demo_id in demo_ids:
        chunks.append(downsample(ds.frames(where[demo_id])[0], size))
        offsets.append(row)
        row += len(chunks[-1])
    chunks.append(np.zeros((1, 3, size, size), np.uint8))
    frames = np.concatenate(chunks)
    if path is not None:
        buffer = io.BytesIO()
        np.savez(buffer, frames=frames, offsets=np.array(offsets, np.int64))
        write_atomic(path, buffer.getvalue())
    return frames, dict(zip(demo_ids, offsets, strict=True)), actions


def load_table(
    run: Path, dataset: str = "hd70k", size: int = DEFAULT_SIZE, cache: bool = True
) -> StudyTable:
    """The study table of a dataset of run folder `run` (runs/<preset>), from the hcot samples
    (runs/<preset>/qa) and the cleaned demonstrations (runs/<preset>/demos/clean/<dataset>.jsonl);
    the frame cache goes to runs/<preset>/learnability/."""
    samples = load_dataset(run / "qa", "hcot", dataset)
    demo_ids = sorted({s.provenance["demo_id"] for s in samples})
    frames, offsets, actions = demo_frames(
        run / "demos" / "clean" / f"{dataset}.jsonl",
        demo_ids,
        size,
        run / "learnability" if cache else None,
    )
    return table_from_samples(samples, frames, offsets, actions)


def table_from_samples(
    samples: list[Sample], frames: np.ndarray, offsets: dict[str, int], actions: dict[str, list]
) -> StudyTable:
    """Assemble the table from samples, the frames array (pad row last) and each demo's first
    row and actions. A sample whose label is not its demo's action at that step raises: the two
    files would come from different runs."""
    pad = len(frames) - 1
    words = [chain_words(s) for s in samples]
    vocab = sorted({w for ws in words for w in ws})
    ids = {w: i for i, w in enumerate(vocab)}
    rows: dict[str, list] = {k: [] for k in ("fi", "pa", "t", "y", "sc", "d", "st")}
    for s in samples:
        demo_id, step = s.provenance["demo_id"], int(s.provenance["step"])
        if actions[demo_id][step] != s.action:
            raise ValueError(f"sample {s.sample_id}: label {s.action} but the demo did "
                             f"{actions[demo_id][step]} at step {step}")  # fmt: skip
        rows["fi"].append(frame_history(offsets[demo_id], step, pad))
        rows["pa"].append(history(actions[demo_id], step))
        rows["t"].append(layout.category_id(s.target))
        rows["y"].append(s.action)
        rows["sc"].append(s.provenance["scene"])
        rows["d"].append(demo_id)
        rows["st"].append(step)
    return assemble(frames, rows, [[ids[w] for w in ws] for ws in words], vocab)


def assemble(frames: np.ndarray, rows: dict[str, list], chain: list[list[int]],
             vocab: list[str]) -> StudyTable:  # fmt: skip
    """A table from per-row lists: `fi` frame rows (`frame_history`), `pa` previous actions
    (`history`), `t` target ids, `y` labels, `sc` scenes, `d` episode or demo ids, `st` steps."""
    i64 = np.int64
    return StudyTable(
        frames=frames,
        frame_index=np.array(rows["fi"], i64).reshape(-1, K_MAX + 1),
        prev_actions=np.array(rows["pa"], i64).reshape(-1, K_MAX),
        targets=np.array(rows["t"], i64),
        labels=np.array(rows["y"], i64),
        scenes=np.array(rows["sc"], dtype=object),
        demo_ids=np.array(rows["d"], dtype=object),
        steps=np.array(rows["st"], i64),
        chain=chain,
        vocab=vocab,
    )


def held_out_scenes(scenes: np.ndarray, n_held: int = 3) -> tuple[str, ...]:
    """The scenes held out: the last `n_held` scene ids in sorted order (house_011..house_013 of
    `small`'s 14). Fixed by rule, not chosen by looking at results."""
    names = sorted(set(scenes.tolist()))
    if not 0 < n_held < len(names):
        raise ValueError(f"n_held must be in 1..{len(names) - 1}, got {n_held}")
    return tuple(names[-n_held:])


def split_by_scene(table: StudyTable, held: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(train rows, held-out rows): every sample of a held-out scene is held out."""
    mask = np.isin(table.scenes, list(held))
    return np.flatnonzero(~mask), np.flatnonzero(mask)


# ---- baselines ---------------------------------------------------------------------------------
def majority_class(labels: np.ndarray) -> int:
    """The most common label (the lowest id on a tie)."""
    return int(np.bincount(labels, minlength=N_ACTIONS).argmax())


@dataclass
class LookupBaseline:
    """Predict the most common training label after the same last k actions (majority for a
    history never seen in training). No frame, no target: how much momentum alone explains."""

    k: int
    table: dict[tuple[int, ...], int] | None = None
    fallback: int = MOVE_FORWARD

    def fit(self, prev_actions: np.ndarray, labels: np.ndarray) -> LookupBaseline:
        counts: dict[tuple[int, ...], Counter] = {}
        for key, y in zip(
            map(tuple, prev_actions[:, : self.k].tolist()), labels.tolist(), strict=True
        ):
            counts.setdefault(key, Counter())[y] += 1
        # most common, lowest id on a tie: the same data always give the same table
        self.table = {k: min(c, key=lambda a, c=c: (-c[a], a)) for k, c in counts.items()}
        self.fallback = majority_class(labels)
        return self

    def predict(self, prev_actions: np.ndarray) -> np.ndarray:
        keys = map(tuple, prev_actions[:, : self.k].tolist())
        return np.array([self.table.get(key, self.fallback) for key in keys], np.int64)


# ---- per-class report --------------------------------------------------------------------------
@dataclass(frozen=True)
class ClassReport:
    """Held-out results of one predictor."""

    accuracy: float
    accuracy_low: float
    accuracy_high: float
    """95% percentile interval of the accuracy, resampling held-out demos (their steps are
    correlated, so resampling samples would make the interval too narrow)."""
    balanced_accuracy: float
    """Mean recall over the classes present: majority-class guessing scores 1/n_classes here."""
    recall: np.ndarray
    """(6,) per true class; NaN for a class absent from the held-out labels."""
    precision: np.ndarray
    """(6,) per predicted class; NaN for a class never predicted."""
    support: np.ndarray
    """(6,) held-out samples per true class."""
    confusion: np.ndarray
    """(6, 6) counts, rows the true action, columns the predicted one."""
    majority_accuracy: float
    """Accuracy of always predicting the training majority class on the same rows."""


def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    m = np.zeros((N_ACTIONS, N_ACTIONS), np.int64)
    np.add.at(m, (y_true, y_pred), 1)
    return m


def class_report(
    y_true: np.ndarray,
    y_pred: np.ndarray,
    groups: np.ndarray,
    majority: int,
    n_boot: int = 1000,
    seed: int = 0,
) -> ClassReport:
    """Accuracy (with a demo-resampling interval), per-class recall and precision, confusion."""
    m = confusion_matrix(y_true, y_pred)
    support, predicted = m.sum(axis=1), m.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        recall = np.where(support > 0, np.diag(m) / support, np.nan)
        precision = np.where(predicted > 0, np.diag(m) / predicted, np.nan)
    low, high = _accuracy_interval(y_true == y_pred, groups, n_boot, seed)
    return ClassReport(
        accuracy=float(np.mean(y_true == y_pred)),
        accuracy_low=low,
        accuracy_high=high,
        balanced_accuracy=float(np.nanmean(recall)),
        recall=recall,
        precision=precision,
        support=support,
        confusion=m,
        majority_accuracy=float(np.mean(y_true == majority)),
    )


def _accuracy_interval(
    hits: np.ndarray, groups: np.ndarray, n_boot: int, seed: int
) -> tuple[float, float]:
    names, inverse = np.unique(groups, return_inverse=True)
    right = np.bincount(inverse, weights=hits.astype(float), minlength=len(names))
    total = np.bincount(inverse, minlength=len(names)).astype(float)
    pick = np.random.default_rng(seed).integers(0, len(names), size=(n_boot, len(names)))
    means = right[pick].sum(axis=1) / total[pick].sum(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)
