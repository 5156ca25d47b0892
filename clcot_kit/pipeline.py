"""The stages behind `python -m clcot_kit` and `make reproduce`, each writing under runs/<preset>/.

Every stage is a function `(preset, out, force=False) -> dict` (a short summary), deterministic
in the preset and its seed, and runs through clcot_kit.core.stage.run_stage: it holds the run
folder's lock, writes into a staging folder swapped in whole, records a manifest, and is skipped
when its manifest is current (`force` discards an interrupted build of other inputs).
"""

from __future__ import annotations

import io
import json
import time
from functools import partial
from pathlib import Path

from tqdm.auto import tqdm

from clcot_kit.core.config import Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.records import load_episodes, save_episodes
from clcot_kit.core.runs import run_dir, stage_command  # noqa: F401  (ck.pipeline.run_dir)
from clcot_kit.core.stage import StageRun, hold_run, run_stage
from clcot_kit.demos.cleaning import run_cleaning
from clcot_kit.demos.collect import collect_demos
from clcot_kit.hcot.datasets import export_dataset, run_annotation
from clcot_kit.hcot.prompts import variant_names
from clcot_kit.sim import metrics
from clcot_kit.sim.agents import RandomAgent, outcome_records, run_episodes
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.sim.house import load_scene, scene_ids
from clcot_kit.sim.viz import plot_topdown
from clcot_kit.sim.world import sample_episodes


def build_houses(preset: Preset, out: Path, force: bool = False) -> dict:
    """Generate every scene of the preset; save each as JSON and all of them on one sheet."""
    return run_stage("houses", preset, out, partial(_houses, preset), force=force)


def _houses(preset: Preset, stage: StageRun) -> dict:
    ids = scene_ids(preset.splits)
    all_ids = ids["train"] + ids["val"]
    start = time.perf_counter()
    scenes = [load_scene(s, preset) for s in tqdm(all_ids, desc="houses")]
    seconds = time.perf_counter() - start
    for scene in scenes:
        write_atomic(stage.staging / f"{scene.scene_id}.json", scene.to_json())
    _save_contact_sheet(scenes, ids, stage.staging / "houses.png")
    summary = {
        "scenes": len(scenes),
        "train": len(ids["train"]),
        "val": len(ids["val"]),
        "rooms_mean": round(sum(len(s.rooms) for s in scenes) / len(scenes), 2),
        "objects_mean": round(sum(len(s.objects) for s in scenes) / len(scenes), 2),
    }
    _save_summary(stage.staging / "summary.json", summary)  # no timings: files stay deterministic
    return {**summary, "seconds_per_house": round(seconds / len(scenes), 4)}


def build_episodes(preset: Preset, out: Path, force: bool = False) -> dict:
    """Sample the train and val episode sets (JSON Lines)."""
    return run_stage("episodes", preset, out, partial(_episodes, preset), force=force)


def _episodes(preset: Preset, stage: StageRun) -> dict:
    ids, sp = scene_ids(preset.splits), preset.splits
    sets = {
        "train": sample_episodes(
            preset, ids["train"], sp.train_episodes_per_scene, preset.seed, prefix="train_"
        ),
        "val": sample_episodes(
            preset, ids["val"], sp.val_episodes_per_scene, preset.seed, prefix="val_"
        ),
    }
    for name, records in sets.items():
        save_episodes(stage.staging / f"{name}.jsonl", records)
    summary = {name: len(records) for name, records in sets.items()}
    _save_summary(stage.staging / "summary.json", summary)
    return summary


def evaluate_random_agent(preset: Preset, out: Path, force: bool = False) -> dict:
    """The random agent on the val episodes: SR, SPL, SoftSPL with bootstrap 95% intervals."""
    return run_stage("random-agent", preset, out, partial(_random_agent, preset, out), force=force)


def _random_agent(preset: Preset, out: Path, stage: StageRun) -> dict:
    episodes = load_episodes(out / "episodes" / "val.jsonl")
    env = ObjectNavEnv(preset=preset, split="val")
    trajectories = run_episodes(env, RandomAgent(seed=preset.seed), episodes)
    records = outcome_records(trajectories)
    summary = metrics.summarize(records, seed=preset.seed)
    per_category = metrics.by_category(records, seed=preset.seed)
    table = metrics.format_table(summary) + "\n\n" + metrics.format_table(per_category, "target")
    write_atomic(stage.staging / "random_agent.md", table + "\n")
    result = {"episodes": len(records), "table": table}
    _save_summary(stage.staging / "random_agent.json", {"records": records, **result})
    print(table)
    return {"episodes": len(records)}


def build_demos(preset: Preset, out: Path, force: bool = False) -> dict:
    """Raw human-like and oracle demonstrations (clcot_kit.demos.collect), resumable."""
    return collect_demos(preset, out, force=force)


def clean_demos(preset: Preset, out: Path, force: bool = False) -> dict:
    """The paper's cleaning and the Table I analogue (clcot_kit.demos.cleaning)."""
    result = run_cleaning(preset, out, force=force)
    if "up_to_date" not in result:
        print((out / "demos" / "clean" / "table_one.md").read_text())
    return result


def annotate(
    preset: Preset, out: Path, variants: tuple[str, ...] | None = None, force: bool = False
) -> dict:
    """H-CoT annotation into QA datasets (clcot_kit.hcot.datasets), for the config's variant or the
    given ones (one hidden pass serves them all), resumable per demonstration."""
    return run_annotation(preset, out, variants, force=force)


def export(
    preset: Preset, out: Path, variant: str = "hcot", dataset: str | None = None,
    force: bool = False,
) -> Path:  # fmt: skip
    """One annotated dataset as InternVL chat JSONL (checked), in exports/<variant>-<dataset>/."""
    return export_dataset(preset, out, variant, dataset or preset.annotate.export_dataset, force)


def pretrain(preset: Preset, out: Path, force: bool = False) -> dict:
    """Stage 0: the compact VLM's tokenizer and base weights (clcot_kit.training.stages)."""
    from clcot_kit.training import stages as training  # torch and transformers: load on use

    return training.pretrain(preset, out, force=force)


def finetune(
    preset: Preset, out: Path, variant: str | None = None, dataset: str | None = None,
    weighting: str | None = None, history: int | None = None, force: bool = False,
    blocked: bool | None = None,
) -> dict:  # fmt: skip
    """Stage 1: LoRA fine-tuning on one QA dataset (clcot_kit.training.stages)."""
    from clcot_kit.training import stages as training

    return training.finetune(
        preset, out, variant, dataset, weighting, history, force=force, blocked=blocked
    )


def reactive_finetune(
    preset: Preset, out: Path, variant: str | None = None, weighting: str | None = None,
    history: int | None = None, force: bool = False, blocked: bool | None = None,
) -> dict:  # fmt: skip
    """Issue 12 §0's second route: an adapter trained on the reactive demonstrator's chains
    (clcot_kit.training.reactive_vlm; not part of `reproduce`)."""
    from clcot_kit.training import reactive_vlm

    return reactive_vlm.reactive_finetune(
        preset, out, variant, weighting, history, force=force, blocked=blocked
    )


def reproduce(preset: Preset, out: Path, force: bool = False) -> dict:
    """Every stage of this release, in order; a stage whose manifest is current is skipped."""
    with hold_run(out, "reproduce"):  # one lock for the whole run: no stage of another between
        return {
            "houses": build_houses(preset, out, force),
            "episodes": build_episodes(preset, out, force),
            "random_agent": evaluate_random_agent(preset, out, force),
            "demos": build_demos(preset, out, force),
            "clean": clean_demos(preset, out, force),
            "annotate": annotate(preset, out, variant_names(), force),
            "pretrain": pretrain(preset, out, force),
            "finetune": finetune(preset, out, force=force),
        }


def _save_summary(path: Path, summary: dict) -> None:
    write_atomic(path, json.dumps(summary, indent=1, default=str) + "\n")


def _save_contact_sheet(scenes, ids: dict, path: Path) -> None:
    # A bare Figure (no pyplot): saving a sheet must not switch the caller's backend or leave
    # figures open in a notebook. Imported here: `import clcot_kit` does not load matplotlib.
    from matplotlib.figure import Figure

    cols = min(6, len(scenes))
    rows = -(-len(scenes) // cols)
    fig = Figure(figsize=(3.2 * cols, 3.2 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    val = set(ids["val"])
    for ax, scene in zip(axes.flat, scenes, strict=False):
        plot_topdown(scene, ax=ax, show_labels=False)
        ax.set_title(
            f"{scene.scene_id} ({'val' if scene.scene_id in val else 'train'})", fontsize=8
        )
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in list(axes.flat)[len(scenes) :]:
        ax.axis("off")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    write_atomic(path, buf.getvalue())
