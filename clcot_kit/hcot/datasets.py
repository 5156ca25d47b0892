"""QA datasets: cleaned demonstrations -> annotated samples (`python -m clcot_kit annotate`).

For every demonstration of the cleaned training sets (AnnotateConfig.datasets) the kept steps
(annotate.select_steps) are annotated once by the hidden H-CoT pass, their frames written as PNG,
and one sample per step and variant written to runs/<preset>/qa/<variant>/samples.jsonl, with
qa/datasets.json naming each dataset's demos and an InternVL export of one dataset beside it
(clcot_kit.hcot.qa lists the files). Images are written to a fresh folder that replaces qa/images
only when all are done, so an interrupted run never leaves images of another run beside new text.

Before anything runs, `check_annotate_config` checks the config: each round's answerer against its
registry (clcot_kit.hcot.answerers), the variant against data/prompts, the dataset names against
Table I's spec (clcot_kit.core.datasets). Each variant's summary.json counts, per dataset, the
samples whose step took a fallback (`fallbacks`, e.g. `P2_unparsed`: see clcot_kit.hcot.annotate).

Each step draws its random numbers from its own generator, seeded by (preset seed, demo id, step):
a sample does not change when other demonstrations are added, and the same preset and seed give
the same bytes.
"""

from __future__ import annotations

import io
import json
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from clcot_kit.core import datasets as spec
from clcot_kit.core import layout
from clcot_kit.core.config import AnnotateConfig, Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.runs import stage_command
from clcot_kit.demos.files import load_demos
from clcot_kit.demos.record import Demo
from clcot_kit.hcot import prompts as pr
from clcot_kit.hcot.annotate import (
    HIDDEN_ROUNDS,
    Annotator,
    StepNotes,
    conversation_fields,
    select_steps,
)
from clcot_kit.hcot.answerers import (
    FALLBACKS,
    check_answerers,
    knowledge_source_names,
    make_knowledge,
)
from clcot_kit.hcot.confidence import ALIGNMENTS, weight
from clcot_kit.hcot.knowledge import KnowledgeSource
from clcot_kit.hcot.qa import (
    WRONG_KINDS,
    Sample,
    error_rates,
    export_internvl,
    load_dataset,
    save_samples,
    wrong_mask,
)
from clcot_kit.sim.world import get_world


def build_knowledge(
    preset: Preset, out: Path, names: tuple[str, ...] | None = None
) -> dict[str, KnowledgeSource]:
    """The named knowledge sources (default: every registered one,
    answerers.knowledge_source_names()); the embedding tables are cached in out/knowledge/."""
    names = knowledge_source_names() if names is None else names
    return {n: make_knowledge(n, preset, out / "knowledge") for n in names}


def make_annotator(preset: Preset, out: Path, knowledge: dict | None = None) -> Annotator:
    """An Annotator for the preset's AnnotateConfig: the knowledge sources it names are taken
    from `knowledge` or built (cached in out/knowledge/), the model of the rounds set to
    `transformers` is loaded from annotate.model_path."""
    return Annotator(preset, knowledge, cache_dir=out / "knowledge")


def check_annotate_config(cfg: AnnotateConfig) -> None:
    """What the annotate stage checks before it starts, each with a clear error: the answerers
    against their registries, the variant against data/prompts, the datasets against Table I's
    spec (clcot_kit.core.datasets: training rows only)."""
    check_answerers(cfg)
    pr.check_variant(cfg.variant)
    for name in cfg.datasets:
        check_training_dataset(name, "annotate.datasets")
    check_training_dataset(cfg.export_dataset, "annotate.export_dataset")


def check_training_dataset(name: str, where: str) -> spec.DatasetSpec:
    """The spec of a training dataset (a QA dataset), or a ValueError naming `where`."""
    if name not in spec.TRAINING_KEYS:
        raise ValueError(
            f"{where}: no dataset {name!r}; allowed values: {', '.join(spec.TRAINING_KEYS)} "
            "(Table I's training rows, clcot_kit.core.datasets)"
        )
    return spec.dataset(name)


def step_rng(seed: int, demo_id: str, step: int) -> np.random.Generator:
    return np.random.default_rng([seed, step, *demo_id.encode()])


def annotate_demo(annotator: Annotator, demo: Demo, preset: Preset, image_root: Path | None = None):
    """Yield (step, notes) for the demo's kept steps; write each frame's PNG under image_root
    (a qa folder's images/ layout: image_root / image_path(...) without its "images/")."""
    world = get_world(demo.scene_id, preset)
    cfg = preset.annotate
    for step in select_steps(demo.actions, cfg.keep_forward_every, cfg.keep_turn_every):
        rng = step_rng(preset.seed, demo.demo_id, step)
        notes, frame = annotator.annotate_step(
            world, demo.category, demo.poses[step], demo.actions[step], rng
        )
        if image_root is not None:
            path = image_root / image_path(demo.demo_id, step).removeprefix("images/")
            path.parent.mkdir(parents=True, exist_ok=True)
            stride = cfg.image_stride
            # a plain write: the whole folder is fresh and replaces qa/images only when complete
            path.write_bytes(png_bytes(frame.rgb[::stride, ::stride]))
        yield step, notes


def sample_id(demo_id: str, step: int) -> str:
    return f"{demo_id}_s{step:04d}"


def image_path(demo_id: str, step: int) -> str:
    return f"images/{demo_id}/{step:04d}.png"


def png_bytes(rgb: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb)).save(
        buf, format="PNG"
    )  # no metadata: same pixels, same bytes
    return buf.getvalue()


def make_sample(notes: StepNotes, demo: Demo, step: int, template: pr.Template) -> Sample:
    """The sample of one step in one variant's conversation."""
    suggestion = notes.suggestion["kind"] if notes.suggestion else ""
    return Sample(
        sample_id=sample_id(demo.demo_id, step),
        variant=template.name,
        image=image_path(demo.demo_id, step),
        target=notes.target,
        action=notes.action,
        conversation=pr.render_conversation(template, conversation_fields(notes)),
        confidence=notes.confidence,
        alignment=notes.alignment,
        detection_certainty=round(notes.certainty, 4),
        suggestion=suggestion,
        hallucinated=notes.hallucinated,
        correct={**{r: notes.correct[r] for r in HIDDEN_ROUNDS}, "all": notes.correct["all"]},
        provenance={
            "scene": demo.scene_id,
            "demo_id": demo.demo_id,
            "episode_id": demo.episode.episode_id,
            "step": step,
            "demonstrator": demo.demonstrator,
            "pose": [round(float(v), 4) for v in demo.poses[step]],
        },
    )


def run_annotation(preset: Preset, out: Path, variants: tuple[str, ...] | None = None) -> dict:
    """The `annotate` stage: every configured cleaned dataset, in each variant (default: the
    config's variant), written under out/qa/. Returns a short summary per variant."""
    check_annotate_config(preset.annotate)
    variants = variants or (preset.annotate.variant,)
    templates = {v: pr.load_template(v) for v in variants}
    datasets = _load_datasets(preset, out)
    annotator = make_annotator(preset, out)
    qa_root = out / "qa"
    unique = {d.demo_id: d for demos in datasets.values() for d in demos}
    fresh = qa_root / "images.partial"
    shutil.rmtree(fresh, ignore_errors=True)  # what an interrupted run left
    fresh.mkdir(parents=True)
    steps: dict[str, list[tuple[int, StepNotes]]] = {}
    for demo_id in tqdm(sorted(unique), desc=f"annotate {preset.name}"):
        steps[demo_id] = list(annotate_demo(annotator, unique[demo_id], preset, fresh))
    shutil.rmtree(qa_root / "images", ignore_errors=True)
    fresh.rename(qa_root / "images")
    members = {name: sorted(d.demo_id for d in demos) for name, demos in datasets.items()}
    write_atomic(qa_root / "datasets.json", json.dumps(members, indent=1) + "\n")
    fallbacks = {sample_id(demo_id, step): notes.fallbacks
                 for demo_id, kept in steps.items() for step, notes in kept}  # fmt: skip
    summaries = {}
    for variant, template in templates.items():
        samples = [make_sample(notes, unique[demo_id], step, template)
                   for demo_id in sorted(steps) for step, notes in steps[demo_id]]  # fmt: skip
        written = _write_variant(preset, qa_root, template.name, samples, members, fallbacks,
                                 annotator.answerers)  # fmt: skip
        summaries[variant] = written
    return summaries


def _load_datasets(preset: Preset, out: Path) -> dict[str, list[Demo]]:
    clean = out / "demos" / "clean"
    datasets = {}
    for name in preset.annotate.datasets:
        path = clean / f"{name}.jsonl"
        if not path.exists():
            raise ValueError(
                f"{path}: no cleaned dataset {name!r}; run `{stage_command('clean', preset, out)}` "
                f"first (annotate.datasets = {preset.annotate.datasets})"
            )
        datasets[name] = load_demos(path)
    return datasets


def _write_variant(preset, qa_root, variant, samples, members, fallbacks, answerers) -> dict:
    folder = qa_root / variant
    save_samples(folder / "samples.jsonl", samples)
    per_dataset = {}
    for name, demo_ids in members.items():
        ids = set(demo_ids)
        subset = [s for s in samples if s.provenance["demo_id"] in ids]
        if spec.dataset(name).categories == "seen":
            check_seen_only(subset, folder / "samples.jsonl")
        per_dataset[name] = summarize_samples(subset, preset, fallbacks)
        if name == preset.annotate.export_dataset:
            export_internvl(subset, folder / f"{name}.internvl.jsonl", qa_root)
    summary = {"variant": variant, "answerers": answerers, "datasets": per_dataset}
    write_atomic(folder / "summary.json", json.dumps(summary, indent=1, sort_keys=True) + "\n")
    first = preset.annotate.datasets[0]
    return {"samples": {n: s["samples"] for n, s in per_dataset.items()},
            "auroc": per_dataset[first]["auroc"]}  # fmt: skip


def export_dataset(preset: Preset, out: Path, variant: str, dataset: str) -> Path:
    """Write (and check) the InternVL chat JSONL of one annotated dataset in one variant."""
    pr.check_variant(variant)
    check_training_dataset(dataset, "export --dataset")
    qa_root = out / "qa"
    samples = load_dataset(qa_root, variant, dataset)
    return export_internvl(samples, qa_root / variant / f"{dataset}.internvl.jsonl", qa_root)


def check_seen_only(samples: list[Sample], where: Path) -> None:
    """The object-generalisation training set must not mention an unseen target."""
    unseen = sorted({s.target for s in samples} & set(layout.UNSEEN_CATEGORIES))
    if unseen:
        raise ValueError(f"{where}: unseen target(s) {unseen} in a C16 (seen-only) dataset")


def summarize_samples(
    samples: list[Sample], preset: Preset, fallbacks: dict[str, list[str]] | None = None
) -> dict:
    """Counts, per-round error rates against the truth, alignment shares, confidence statistics,
    and how well confidence separates wrong annotations from right ones (AUROC). With
    `fallbacks` (sample id -> the fallbacks its step took, StepNotes.fallbacks) also how many
    samples took each fallback (answerers.FALLBACKS), e.g. {"P2_unparsed": 0}."""
    n = len(samples)
    errors = error_rates([s.correct for s in samples])
    c = np.array([s.confidence for s in samples])
    cfg = preset.confidence
    wrong = {k: wrong_mask(samples, k) for k in WRONG_KINDS}
    summary = {
        "samples": n,
        "actions": dict(sorted(Counter(s.action for s in samples).items())),
        "error_rate": errors,
        "alignment": {a: sum(s.alignment == a for s in samples) for a in ALIGNMENTS},
        "confidence_mean": round(float(c.mean()), 4) if n else None,
        # AUROC of 1 - c for finding each kind of wrong sample: 0.5 is chance, 1 perfect
        "auroc": {k: auroc(1 - c, v) for k, v in wrong.items()},
        "effective_size": round(float(weight(c, cfg.alpha, cfg.beta).sum()), 2) if n else 0,
    }
    if fallbacks is not None:
        taken = Counter(f for s in samples for f in fallbacks.get(s.sample_id, ()))
        summary["fallbacks"] = {f: taken[f] for f in FALLBACKS}
    return summary


def auroc(score: np.ndarray, positive: np.ndarray) -> float | None:
    """Area under the ROC curve of `score` for finding the positives (ties count half): the
    chance that a random wrong sample scores above a random right one. None if a class is empty."""
    score, positive = np.asarray(score, float), np.asarray(positive, bool)
    if positive.all() or not positive.any():
        return None
    from sklearn.metrics import roc_auc_score  # imported on use: it takes a second

    return round(float(roc_auc_score(positive, score)), 4)
