"""The stages behind `python -m clcot_kit` and `make reproduce`, each writing under runs/<preset>/.

Every stage is a function `(preset, out) -> dict` (the dict is a short summary, also saved as JSON),
deterministic in the preset and its seed.
"""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

from tqdm.auto import tqdm

from clcot_kit.core.config import Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.records import load_episodes, save_episodes
from clcot_kit.core.runs import run_dir, stage_command  # noqa: F401  (ck.pipeline.run_dir)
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


def build_houses(preset: Preset, out: Path) -> dict:
    """Generate every scene of the preset; save each as JSON and all of them on one sheet."""
    ids = scene_ids(preset.splits)
    all_ids = ids["train"] + ids["val"]
    start = time.perf_counter()
    scenes = [load_scene(s, preset) for s in tqdm(all_ids, desc="houses")]
    seconds = time.perf_counter() - start
    for scene in scenes:
        write_atomic(out / "houses" / f"{scene.scene_id}.json", scene.to_json())
    _save_contact_sheet(scenes, ids, out / "houses" / "houses.png")
    summary = {
        "scenes": len(scenes),
        "train": len(ids["train"]),
        "val": len(ids["val"]),
        "rooms_mean": round(sum(len(s.rooms) for s in scenes) / len(scenes), 2),
        "objects_mean": round(sum(len(s.objects) for s in scenes) / len(scenes), 2),
    }
    _save_summary(out / "houses" / "summary.json", summary)  # no timings: files stay deterministic
    return {**summary, "seconds_per_house": round(seconds / len(scenes), 4)}


def build_episodes(preset: Preset, out: Path) -> dict:
    """Sample the train and val episode sets (JSON Lines)."""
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
        save_episodes(out / "episodes" / f"{name}.jsonl", records)
    summary = {name: len(records) for name, records in sets.items()}
    _save_summary(out / "episodes" / "summary.json", summary)
    return summary


def evaluate_random_agent(preset: Preset, out: Path) -> dict:
    """The random agent on the val episodes: SR, SPL, SoftSPL with bootstrap 95% intervals."""
    path = out / "episodes" / "val.jsonl"
    if not path.exists():
        build_episodes(preset, out)
    episodes = load_episodes(path)
    env = ObjectNavEnv(preset=preset, split="val")
    trajectories = run_episodes(env, RandomAgent(seed=preset.seed), episodes)
    records = outcome_records(trajectories)
    summary = metrics.summarize(records, seed=preset.seed)
    per_category = metrics.by_category(records, seed=preset.seed)
    table = metrics.format_table(summary) + "\n\n" + metrics.format_table(per_category, "target")
    write_atomic(out / "sim" / "random_agent.md", table + "\n")
    result = {"episodes": len(records), "table": table}
    _save_summary(out / "sim" / "random_agent.json", {"records": records, **result})
    print(table)
    return {"episodes": len(records)}


def build_demos(preset: Preset, out: Path) -> dict:
    """Raw human-like and oracle demonstrations (clcot_kit.demos.collect), resumable."""
    return collect_demos(preset, out)


def clean_demos(preset: Preset, out: Path) -> dict:
    """The paper's cleaning and the Table I analogue (clcot_kit.demos.cleaning)."""
    if not (out / "demos" / "raw" / "train.jsonl").exists():
        raise ValueError(
            f"no raw demonstrations in {out / 'demos' / 'raw'}; run "
            f"`{stage_command('demos', preset, out)}` first"
        )
    result = run_cleaning(preset, out)
    print((out / "demos" / "clean" / "table_one.md").read_text())
    return result


def annotate(preset: Preset, out: Path, variants: tuple[str, ...] | None = None) -> dict:
    """H-CoT annotation into QA datasets (clcot_kit.hcot.datasets), for the config's variant or the
    given ones (one hidden pass serves them all)."""
    if not (out / "demos" / "clean").exists():
        raise ValueError(
            f"no cleaned demonstrations in {out / 'demos' / 'clean'}; run "
            f"`{stage_command('clean', preset, out)}` first"
        )
    return run_annotation(preset, out, variants)


def export(preset: Preset, out: Path, variant: str = "hcot", dataset: str | None = None) -> Path:
    """One annotated dataset as InternVL chat JSONL (checked), next to the variant's samples."""
    return export_dataset(preset, out, variant, dataset or preset.annotate.export_dataset)


def reproduce(preset: Preset, out: Path) -> dict:
    """Every stage of this release, in order."""
    return {
        "houses": build_houses(preset, out),
        "episodes": build_episodes(preset, out),
        "random_agent": evaluate_random_agent(preset, out),
        "demos": build_demos(preset, out),
        "clean": clean_demos(preset, out),
        "annotate": annotate(preset, out, variant_names()),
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
