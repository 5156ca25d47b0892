"""Issue 12, §0, the second route on small: is a reason the policy can see learnable, closed loop?

    python benchmarks/reactive_teacher.py                       # ~25 min under load; records
    python benchmarks/reactive_teacher.py --train-per-scene 3 --val-per-scene 3 --no-record

The reactive demonstrator (clcot_kit.demos.reactive: no map; each action follows from its frame,
its last step, its last actions and a seeded coin) plays the first `--train-per-scene` train
episodes of each training house (`prior_study.study_episodes`, valid starts). Its steps make a
learnability table (clcot_kit.training.reactive_study), split by scene as the searcher's study
splits (`learnability.held_out_scenes`). One classifier per input set is trained with the study's
`TrainConfig` and scored on the held-out scenes (accuracy with a 95% interval resampling episodes,
recall per class), then played in closed loop on the first `--val-per-scene` val episodes of each
novel house, seeing only `rgb`, `objectgoal` and its own past. The demonstrator stops once per
success, so stop is ~0.2% of the labels: the last model is the richest input set again with the
stop class weighted by sqrt(majority count / stop count), a rule fixed before measuring. The
demonstrator itself and the human-like searcher play the same val episodes: SR and SPL with 95%
bootstrap intervals, and each policy's SR over the searcher's (issue 12's goal: >= 0.5).
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from results_file import machine_stamp, publish  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.demos import prior_study as ps  # noqa: E402
from clcot_kit.sim.metrics import summarize  # noqa: E402
from clcot_kit.training import learnability as lb  # noqa: E402
from clcot_kit.training import learnability_models as lm  # noqa: E402
from clcot_kit.training import reactive_study as rs  # noqa: E402

INPUT_SETS = (
    lm.InputSet("frame+target"),
    lm.InputSet("+actions", k_actions=4),
    lm.InputSet("+actions+frames", k_actions=4, k_frames=4),
)
"""The study's input sets that have a closed-loop version (k = 4, as in the searcher's study)."""


def cell(m) -> str:
    return f"{100 * m.mean:.1f} [{100 * m.low:.1f}, {100 * m.high:.1f}]"


def outcome_rows(name: str, records: list[dict], searcher_sr: float | None, preset) -> list:
    """SR / SPL, the ratio to the searcher's SR, and how many episodes a stop ended (an episode
    that reached the task's step limit was not stopped)."""
    s = summarize(records, ("success", "spl"), seed=preset.seed).metrics
    rows = [(f"{name}: SR / SPL (%) [95%]", f"{cell(s['success'])} / {cell(s['spl'])}")]
    if searcher_sr is not None:
        rows.append((f"{name}: SR / searcher SR", f"{s['success'].mean / searcher_sr:.2f}"))
    stopped = np.mean([r["steps"] < preset.task.max_steps for r in records])
    rows.append((f"{name}: episodes ended by a stop, mean steps", f"{100 * stopped:.1f}%, "
                 f"{np.mean([r['steps'] for r in records]):.0f}"))  # fmt: skip
    return rows


def offline_rows(table, train, held, inputs, cfg, majority, name) -> tuple[lm.Classifier, list]:
    model = lm.fit(table, train, inputs, cfg)
    rep = lb.class_report(
        table.labels[held], lm.predict(model, table, held).argmax(1), table.demo_ids[held],
        majority,
    )  # fmt: skip
    acc = f"{rep.accuracy:.3f} [{rep.accuracy_low:.3f}, {rep.accuracy_high:.3f}]"
    recall = " / ".join("-" if np.isnan(v) else f"{v:.2f}" for v in rep.recall)
    return model, [
        (f"{name}: held-out accuracy [95%] ({model.train_seconds:.0f} s)", acc),
        (f"{name}: recall per class", recall),
    ]


def baselines(preset, train_per_scene: int, val_per_scene: int) -> tuple[list, list, float, list]:
    """(train episodes, val episodes, the searcher's val SR, rows): the first episodes of each
    house, and the searcher's and the demonstrator's outcomes on the val ones (shared with
    benchmarks/reactive_dagger.py)."""
    train_eps = ps.first_per_scene(ps.study_episodes(preset, "train"), train_per_scene)
    val_eps = ps.first_per_scene(ps.study_episodes(preset, "val"), val_per_scene)
    searcher = ps.run_study(preset, val_eps, ("searcher_layout",))["searcher_layout"]
    base_sr = summarize(searcher, ("success",), seed=preset.seed).metrics["success"].mean
    rows = [("episodes: train (houses) / val (novel houses)",
             f"{len(train_eps)} ({len({e.scene_id for e in train_eps})}) / {len(val_eps)} "
             f"({len({e.scene_id for e in val_eps})})")]  # fmt: skip
    rows += outcome_rows("human-like searcher", searcher, None, preset)
    _, _, teacher_val = rs.play(preset, val_eps, "val")
    rows += outcome_rows("reactive demonstrator", teacher_val, base_sr, preset)
    return train_eps, val_eps, base_sr, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-per-scene", type=int, default=8)
    parser.add_argument("--val-per-scene", type=int, default=10)
    parser.add_argument("--no-record", action="store_true")
    args = parser.parse_args()
    start = time.perf_counter()
    preset = ck.get_preset("small")
    train_eps, val_eps, base_sr, rows = baselines(preset, args.train_per_scene, args.val_per_scene)
    frames, actions, teacher_train = rs.play(preset, train_eps, "train")
    train_sr = np.mean([r["success"] for r in teacher_train])
    table = rs.teacher_table(train_eps, frames, actions)
    held_scenes = lb.held_out_scenes(table.scenes)
    train, held = lb.split_by_scene(table, held_scenes)
    majority = lb.majority_class(table.labels[train])
    rows += [("reactive demonstrator on its train episodes: SR (%)", f"{100 * train_sr:.1f}"),
             ("table: steps train / held-out (held-out houses)",
              f"{len(train):,} / {len(held):,} ({', '.join(held_scenes)})"),
             ("labels stop / forward / left / right / up / down",
              " / ".join(str(n) for n in np.bincount(table.labels, minlength=6)))]  # fmt: skip
    maj = lb.class_report(table.labels[held], np.full(len(held), majority),
                          table.demo_ids[held], majority)  # fmt: skip
    rows.append(("majority: held-out accuracy", f"{maj.accuracy:.3f}"))
    cfg = lm.TrainConfig(seed=preset.seed)
    counts = np.bincount(table.labels[train], minlength=6)
    stop_weight = float(np.sqrt(counts.max() / max(counts[0], 1)))
    rows.append(
        ("stop weight of the last model: sqrt(majority / stop count)", f"{stop_weight:.1f}")
    )
    runs = [(i, cfg, i.name) for i in INPUT_SETS]
    last = INPUT_SETS[-1]
    runs.append((last, replace(cfg, stop_weight=stop_weight), f"{last.name}, stop weighted"))
    for inputs, train_cfg, name in runs:
        model, new = offline_rows(table, train, held, inputs, train_cfg, majority, name)
        records = lm.closed_loop(preset, lm.ClassifierPolicy(model, name), val_eps)
        rows += new + outcome_rows(f"closed loop {name}", records, base_sr, preset)
        print(*rows[-5:], sep="\n", flush=True)
    rows.append(("wall time, s", f"{time.perf_counter() - start:.0f}"))
    stamp = machine_stamp(
        f"preset small, seed {preset.seed}, 1 thread, frames {lb.DEFAULT_SIZE}x{lb.DEFAULT_SIZE}, "
        f"{cfg.epochs} epochs; classes are stop / forward / left / right / up / down"
    )
    publish(
        "reactive_teacher", "A demonstrator whose reason the policy can see (issue 12, §0)",
        stamp, rows, not args.no_record,
    )  # fmt: skip


if __name__ == "__main__":
    main()
