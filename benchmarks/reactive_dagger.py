"""Issue 12, §0: does DAgger (on-policy rows) make imitation of the reactive demonstrator navigate?

    python benchmarks/reactive_dagger.py                    # ~90 min on shared cores; records
    python benchmarks/reactive_dagger.py --train-per-scene 1 --val-per-scene 2 --rounds 1 \
        --epochs 1 --no-record                              # a smoke run, ~1 min

Round 0 trains the `+actions+frames` classifier of the reactive study (`benchmarks/
reactive_teacher.py`: the current 32x32 frame, the last 4 frames and actions, the target) on
the demonstrator's own episodes: behaviour cloning. `--inputs both` (the default) runs it, then
the same input set with each frame's depth as a fourth channel (`+depth`: the demonstrator
turns 0.6 m before a wall, and in RGB a wall at 0.3 m can look like one at 1 m). Each later
round plays the last classifier on the same training episodes with the demonstrator shadowing it
(clcot_kit.training.reactive_dagger), adds the demonstrator's labels for the states the learner
reached, and trains again from scratch on all rows. Every round's classifier then plays the
first `--val-per-scene` val episodes of each novel house, seeing only `rgb` (and `depth` for
`+depth`), `objectgoal` and its own past: SR and SPL with 95% bootstrap intervals, its SR over
the human-like searcher's on the same episodes (issue 12's goal: >= 0.5), the share of its
forward moves that were blocked, and its action shares.
The demonstrator's own val SR is the ceiling of any imitation of it.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

from reactive_teacher import INPUT_SETS, baselines, cell  # noqa: E402
from results_file import machine_stamp, publish  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.training import learnability as lb  # noqa: E402
from clcot_kit.training import learnability_models as lm  # noqa: E402
from clcot_kit.training import reactive_dagger as rd  # noqa: E402


def round_rows(preset, result: rd.DaggerRound, name: str, val_eps, base_sr: float) -> list:
    """A round's collection figures, then its classifier's closed loop on val."""
    score = rd.score_round(preset, result, val_eps, name)
    sr, spl = score.summary.metrics["success"], score.summary.metrics["spl"]
    return [
        (f"{name}: rows trained on; train s", f"{result.rows:,}; {result.model.train_seconds:.0f}"),
        (f"{name}: collector's train SR (%); its steps = demonstrator's",
         f"{100 * result.collector_sr:.1f}; {result.agreement:.3f}"),
        (f"{name} closed loop: SR / SPL (%) [95%]", f"{cell(sr)} / {cell(spl)}"),
        (f"{name} closed loop: SR / searcher SR", f"{sr.mean / base_sr:.2f}"),
        (f"{name} closed loop: episodes ended by a stop, mean steps",
         f"{100 * score.stopped:.1f}%, {score.mean_steps:.0f}"),
        (f"{name} closed loop: action shares stop / forward / left / right / up / down",
         " / ".join(f"{v:.3f}" for v in score.action_shares)),
        (f"{name} closed loop: forward moves blocked", f"{score.blocked:.2f}"),
    ]  # fmt: skip


def input_sets(which: str) -> list[lm.InputSet]:
    """The reactive study's richest input set, and the same with each frame's depth."""
    rgb = INPUT_SETS[-1]
    depth = replace(rgb, name=f"{rgb.name}+depth", depth=True)
    return {"rgb": [rgb], "depth": [depth], "both": [rgb, depth]}[which]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-per-scene", type=int, default=4)
    parser.add_argument("--val-per-scene", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--epochs", type=int, default=lm.TrainConfig.epochs)
    parser.add_argument("--inputs", choices=("rgb", "depth", "both"), default="both")
    parser.add_argument("--no-record", action="store_true")
    args = parser.parse_args()
    start = time.perf_counter()
    preset = ck.get_preset("small")
    train_eps, val_eps, base_sr, rows = baselines(preset, args.train_per_scene, args.val_per_scene)
    cfg = lm.TrainConfig(seed=preset.seed, epochs=args.epochs)
    for inputs in input_sets(args.inputs):
        for index, result in enumerate(rd.dagger(preset, train_eps, inputs, args.rounds, cfg)):
            name = f"{inputs.name}, round {index}"
            rows += round_rows(preset, result, name, val_eps, base_sr)
            print(*rows[-7:], sep="\n", flush=True)
    rows.append(("wall time, s", f"{time.perf_counter() - start:.0f}"))
    stamp = machine_stamp(
        f"preset small, seed {preset.seed}, 1 thread, frames "
        f"{lb.DEFAULT_SIZE}x{lb.DEFAULT_SIZE}, {cfg.epochs} epochs a round, DAgger beta 0 after "
        f"round 0"
    )
    publish(
        "reactive_dagger", "DAgger on the reactive demonstrator (issue 12, §0)", stamp, rows,
        not args.no_record,
    )  # fmt: skip


if __name__ == "__main__":
    main()
