"""QA datasets: cleaned demonstrations -> annotated samples (`python -m clcot_kit annotate`).

For every demonstration of the cleaned training sets (AnnotateConfig.datasets) the kept steps
(annotate.select_steps) are annotated once by the hidden H-CoT pass, their frames written as PNG,
and one sample per step and variant written to runs/<preset>/qa/<variant>/samples.jsonl, with
qa/datasets.json naming each dataset's demos and an InternVL export of one dataset beside it
(clcot_kit.hcot.qa lists the files). It is a stage of clcot_kit.core.stage: everything is written
into qa.staging/ (one part file per annotated demo, so an interrupted run resumes per demo), which
replaces qa/ whole only when complete, so images of one run never sit beside another's text.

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
import os
import shutil
from collections import Counter
from functools import partial
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from clcot_kit.core import datasets as spec
from clcot_kit.core import faults, layout
from clcot_kit.core.config import AnnotateConfig, Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.stage import STAGES, StageRun, run_stage, spec_folder
from clcot_kit.demos.files import DemoSet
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
            # a plain write: the staging folder replaces qa/ only when complete, and a demo
            # interrupted half-way is annotated again from its first image
            path.write_bytes(png_bytes(frame.rgb[::stride, ::stride]))
            faults.point("annotate: image written")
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


def run_annotation(
    preset: Preset, out: Path, variants: tuple[str, ...] | None = None, force: bool = False
) -> dict:
    """The `annotate` stage: every configured cleaned dataset, in each variant (default: the
    config's variant), written under out/qa/ through clcot_kit.core.stage (staged, swapped in
    whole, resumable per demonstration). Returns a short summary per variant."""
    check_annotate_config(preset.annotate)
    variants = tuple(variants or (preset.annotate.variant,))
    templates = {v: pr.load_template(v) for v in variants}
    pr.load_suggestions()  # a bad table is an error now, before anything is written
    build = partial(_annotate_stage, preset, out, templates)
    params = {"variants": list(variants)}
    return run_stage("annotate", preset, out, build, params=params, force=force)


def _annotate_stage(preset: Preset, out: Path, templates: dict, stage: StageRun) -> dict:
    clean_dir, knowledge_dir = out / "demos" / "clean", out / "knowledge"
    return annotate_folder(preset, clean_dir, stage.staging, tuple(templates), knowledge_dir,
                           on_start=stage.expect)  # fmt: skip


def annotate_folder(
    preset: Preset,
    clean_dir: Path,
    qa_dir: Path,
    variants: tuple[str, ...],
    knowledge_dir: Path | None = None,
    on_start=None,
) -> dict:
    """The annotate stage's work on any two folders, without the stage's checks: the cleaned
    datasets of `clean_dir` annotated into `qa_dir`, resuming the demos already in
    `qa_dir/parts/`. `on_start({"parts": n})` is told how many demos there are to annotate."""
    templates = {v: pr.load_template(v) for v in variants}
    datasets = _load_datasets(preset, clean_dir)
    unique = {d.demo_id: d for demos in datasets.values() for d in demos}
    parts = qa_dir / "parts"  # one file per annotated demo: what a resumed run skips
    parts.mkdir(parents=True, exist_ok=True)
    if on_start is not None:
        on_start({"parts": len(unique)})
    annotator = None  # built on first use: a resumed run with nothing left loads no model
    done = {p.stem for p in parts.glob("*.json")}
    for demo_id in tqdm(sorted(unique), desc=f"annotate {preset.name}", initial=len(done)):
        if demo_id in done:
            continue
        annotator = annotator or Annotator(preset, None, cache_dir=knowledge_dir)
        kept = list(annotate_demo(annotator, unique[demo_id], preset, qa_dir / "images"))
        part = {"samples": {v: [make_sample(notes, unique[demo_id], step, t).to_dict()
                                for step, notes in kept] for v, t in templates.items()},
                "fallbacks": {sample_id(demo_id, step): notes.fallbacks for step, notes in kept},
                "answerers": annotator.answerers}  # fmt: skip
        write_atomic(parts / f"{demo_id}.json", json.dumps(part, sort_keys=True))
        faults.point("annotate: demo done")
    return _assemble(preset, qa_dir, templates, datasets, parts)


def _assemble(preset, qa_root: Path, templates: dict, datasets: dict, parts: Path) -> dict:
    """The per-demo parts -> samples.jsonl, summary and export per variant, datasets.json."""
    loaded = [json.loads(p.read_text(encoding="utf-8")) for p in sorted(parts.glob("*.json"))]
    members = {name: sorted(d.demo_id for d in demos) for name, demos in datasets.items()}
    write_atomic(qa_root / "datasets.json", json.dumps(members, indent=1) + "\n")
    fallbacks = {k: v for part in loaded for k, v in part["fallbacks"].items()}
    answerers = loaded[0]["answerers"] if loaded else {}
    summaries = {}
    for variant in templates:
        where = f"{parts}: variant {variant}"
        samples = [Sample.from_dict(d, where, tuple(templates))
                   for part in loaded for d in part["samples"][variant]]  # fmt: skip
        summaries[variant] = _write_variant(
            preset, qa_root, variant, samples, members, fallbacks, answerers
        )
    shutil.rmtree(parts)
    return summaries


def _load_datasets(preset: Preset, clean: Path) -> dict[str, list[Demo]]:
    datasets = {}
    for name in preset.annotate.datasets:
        path = clean / f"{name}.jsonl"
        if not path.exists():
            raise ValueError(
                f"{path}: no cleaned dataset {name!r} (annotate.datasets = "
                f"{preset.annotate.datasets}); rerun clean"
            )
        demo_set = DemoSet(path)
        demo_set.check_unique()  # a repeated line would enter datasets.json twice
        datasets[name] = list(demo_set)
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


def export_dataset(
    preset: Preset, out: Path, variant: str, dataset: str, force: bool = False
) -> Path:
    """The `export` stage: one annotated dataset in one variant as checked InternVL chat JSONL, in
    out/exports/<variant>-<dataset>/ with an InternVL meta file whose `root` is qa/ (the folder
    the image paths are relative to). Returns the JSONL's path."""
    pr.check_variant(variant)
    check_training_dataset(dataset, "export --dataset")
    params = {"variant": variant, "dataset": dataset}
    build = partial(_export_stage, out, variant, dataset)
    run_stage("export", preset, out, build, params=params, force=force)
    return spec_folder(STAGES["export"], out, params) / f"{dataset}.internvl.jsonl"


def _export_stage(out: Path, variant: str, dataset: str, stage: StageRun) -> dict:
    qa_root = out / "qa"
    samples = load_dataset(qa_root, variant, dataset)
    name = f"{dataset}.internvl.jsonl"
    export_internvl(samples, stage.staging / name, qa_root)
    root = os.path.relpath(qa_root, stage.folder)  # "../../qa": the run folder can move
    meta = {f"{variant}_{dataset}": {"root": Path(root).as_posix(), "annotation": name,
            "data_augment": False, "repeat_time": 1, "length": len(samples)}}  # fmt: skip
    write_atomic(stage.staging / "meta.json", json.dumps(meta, indent=1) + "\n")
    return {"samples": len(samples), "file": str(stage.folder / name)}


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
