"""The perception gap (issue 11): a colour lookup against a small CNN, per category, held out.

    python benchmarks/perception_gap.py                 # small preset, updates RESULTS.md
    python benchmarks/perception_gap.py --no-record --preset tiny --tiny
    python benchmarks/perception_gap.py --write-confusions   # also recalibrates the detector

Samples frames in the preset's training and val houses (`clcot_kit.sim.perception`), scores the
best hand-written colour lookup on the val frames, trains the CNN (`perception_cnn`, one thread,
seeded) on the training frames and scores it on the same val frames: instance-level F1 per
category (IoU >= 0.5, true instances of at least `min_instance_area` of the frame required),
miss rates and the largest confusions. The goal: lookup F1 < 0.6, CNN F1 >= 0.8 (means over
categories). With `--write-confusions` the CNN's held-out confusions and misses become
`data/detector_confusions.csv`, the simulated detector's table.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

from results_file import RESULTS, machine_stamp, record_section  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.core import layout  # noqa: E402
from clcot_kit.sim.perception import PerceptionStudyConfig  # noqa: E402
from clcot_kit.sim.perception_report import (  # noqa: E402
    format_table,
    run_study,
    top_confusions,
    write_confusions,
)

NAME = "perception_gap"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="small")
    parser.add_argument("--tiny", action="store_true", help="the tests' budget (seconds)")
    parser.add_argument("--no-record", action="store_true", help="do not write RESULTS.md")
    parser.add_argument("--write-confusions", action="store_true")
    args = parser.parse_args()
    preset = ck.get_preset(args.preset)
    cfg = PerceptionStudyConfig.tiny() if args.tiny else PerceptionStudyConfig()
    result = run_study(preset, cfg)
    section = report(result, preset)
    print(section)
    if not args.no_record:
        record_section(NAME, section, RESULTS)
    if args.write_confusions:
        source = f"benchmarks/perception_gap.py --preset {args.preset} (seed {cfg.seed})"
        path = write_confusions(result.cnn, layout.DATA_DIR / "detector_confusions.csv", source)
        print(f"wrote {path}")


def report(result, preset) -> str:
    cfg, s = result.config, result.seconds
    lookup, cnn = result.lookup.mean_f1(), result.cnn.mean_f1()
    h, w = result.val.depth.shape[1:]
    stamp = machine_stamp(f"preset {preset.name}, {h}x{w} frames, seed {cfg.seed}, torch 1 thread")
    confusions = "\n".join(
        f"| {t} | {p} | {rate:.2f} | {n} |" for t, p, rate, n in top_confusions(result.cnn)
    )
    goal = f"lookup < 0.6: {'met' if lookup < 0.6 else 'not met'}; "
    goal += f"CNN >= 0.8: {'met' if cnn >= 0.8 else 'not met'}"
    return (
        f"## The perception gap (benchmarks/{NAME}.py)\n\n"
        f"Measured {stamp}.\n\n"
        f"{result.n_train} training-house frames, {len(result.val)} val-house frames (held out); "
        f"a true instance counts from {cfg.min_instance_area:.3f} of the frame "
        f"({max(1, round(cfg.min_instance_area * h * w))} px), IoU >= {cfg.iou_threshold}. "
        f"CNN: width {cfg.cnn.width}, {cfg.cnn.levels} levels on frames shrunk "
        f"{cfg.cnn.downsample}x, {cfg.cnn.steps} steps of {cfg.cnn.batch} crops of "
        f"{cfg.cnn.crop} px, peak lr {cfg.cnn.lr:g}, class balance {cfg.cnn.class_balance}, "
        f"region vote {cfg.cnn.region_vote}, {s['training']:.0f} s training; "
        f"lookup {s['lookup']:.1f} s; "
        f"frames {s['frames']:.0f} s.\n\n"
        f"Mean instance F1: lookup {lookup:.2f}, CNN {cnn:.2f} "
        f"(CNN / lookup = {cnn / max(lookup, 1e-9):.2f}). Goal: {goal}.\n\n"
        f"{format_table(result)}\n\n"
        "The CNN's largest held-out confusions (true -> predicted, share of the true "
        "instances):\n\n| true | predicted | rate | instances |\n| --- | --- | --- | --- |\n"
        f"{confusions}\n"
    )


if __name__ == "__main__":
    main()
