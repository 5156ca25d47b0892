"""Command line: `python -m clcot_kit <stage> --preset P`. Outputs go under runs/<preset>/.

Stages of this release:
  houses       generate every scene of the preset's splits; JSON per scene and a contact sheet
  episodes     sample episode sets for the train and val splits
  random-agent run the random agent on the val episodes; metrics with 95% intervals
  demos        collect raw human-like and oracle demonstrations (parallel, resumable)
  clean        the paper's dataset cleaning and the Table I analogue
  annotate     H-CoT annotation of the cleaned demonstrations into QA datasets (--variant)
  export       one annotated dataset in InternVL's chat JSONL (--variant, --dataset)
  reproduce    all of the above, in order (what `make reproduce` runs)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from clcot_kit import pipeline
from clcot_kit.config import ANNOTATE_VARIANTS, PRESETS, get_preset

STAGES = {
    "houses": pipeline.build_houses,
    "episodes": pipeline.build_episodes,
    "random-agent": pipeline.evaluate_random_agent,
    "demos": pipeline.build_demos,
    "clean": pipeline.clean_demos,
    "annotate": pipeline.annotate,
    "export": pipeline.export,
    "reproduce": pipeline.reproduce,
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m clcot_kit",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("stage", choices=sorted(STAGES))
    parser.add_argument(
        "--preset",
        default=None,
        choices=PRESETS,
        help="preset name (default: $CLCOT_PRESET or small)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of every stage: houses, episodes, agents (default 0; outputs of another seed go "
        "to runs/<preset>-seed<N>/)",
    )
    parser.add_argument(
        "--variant",
        default=None,
        choices=(*ANNOTATE_VARIANTS, "all"),
        help="annotate, export: the conversation template (Table IV's rows); all writes the three "
        "from one pass (default: the preset's annotate.variant, hcot)",
    )
    parser.add_argument(
        "--dataset",
        default=None,
        help="export: the dataset (hd70k, hd50k, hd35k, hd35k_c16; default the preset's "
        "annotate.export_dataset)",
    )
    parser.add_argument("--out", default="runs", help="root folder of the outputs (default runs/)")
    args = parser.parse_args(argv)
    base = get_preset(args.preset)
    preset = get_preset(base.name, seed=args.seed, splits=replace(base.splits, seed=args.seed))
    out = Path(args.out) / (preset.name if args.seed == 0 else f"{preset.name}-seed{args.seed}")
    start = time.perf_counter()
    try:
        variant = args.variant or preset.annotate.variant
        variants = ANNOTATE_VARIANTS if variant == "all" else (variant,)
        if args.stage == "annotate":
            result = pipeline.annotate(preset, out, variants)
        elif args.stage == "export":
            dataset = args.dataset or preset.annotate.export_dataset
            result = {v: str(pipeline.export(preset, out, v, dataset)) for v in variants}
        else:
            result = STAGES[args.stage](preset, out)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=1))
    print(
        f"[{args.stage} on preset {preset.name}: {time.perf_counter() - start:.1f} s, "
        f"outputs in {out}/]"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
