"""Command line: `python -m clcot_kit <stage> --preset P`. Outputs go under runs/<preset>/.

Stages of this release:
  houses       generate every scene of the preset's splits; JSON per scene and a contact sheet
  episodes     sample episode sets for the train and val splits
  random-agent run the random agent on the val episodes; metrics with 95% intervals
  demos        collect raw human-like and oracle demonstrations (parallel, resumable)
  clean        the paper's dataset cleaning and the Table I analogue
  annotate     H-CoT annotation of the cleaned demonstrations into QA datasets (--variant)
  export       one annotated dataset in InternVL's chat JSONL (--variant, --dataset), in
               exports/<variant>-<dataset>/
  pretrain     stage 0: the compact VLM's tokenizer and base weights (captions, commonsense QA),
               in models/base/
  finetune     stage 1: a LoRA adapter on one QA dataset (--variant, --dataset, --weighting,
               --history, --blocked), in
               models/<variant>-<dataset>-<weighting>-h<k>/ (h<k>b with --blocked)
  reactive-finetune
               issue 12's second route: an adapter trained on the reactive demonstrator's
               chains (--variant, --weighting, --history, --blocked), in
               models/<variant>-reactive-<weighting>-h<k>/ (h<k>b with --blocked)
  reproduce    every stage above but reactive-finetune, in order (what `make reproduce` runs)

Each stage writes one folder with a manifest (what it read, what it wrote, checksums), holds the
run folder's lock, and swaps its output in whole when complete; a stage whose manifest is current
is skipped, and one whose inputs changed is rebuilt. demos and annotate resume when interrupted.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from clcot_kit import pipeline
from clcot_kit.core.config import PRESETS, Preset, get_preset
from clcot_kit.core.config_training import WEIGHTINGS
from clcot_kit.core.datasets import TRAINING_KEYS
from clcot_kit.core.runs import run_dir
from clcot_kit.hcot.prompts import variant_names

STAGES = {
    "houses": pipeline.build_houses,
    "episodes": pipeline.build_episodes,
    "random-agent": pipeline.evaluate_random_agent,
    "demos": pipeline.build_demos,
    "clean": pipeline.clean_demos,
    "annotate": pipeline.annotate,
    "export": pipeline.export,
    "pretrain": pipeline.pretrain,
    "finetune": pipeline.finetune,
    "reactive-finetune": pipeline.reactive_finetune,
    "reproduce": pipeline.reproduce,
}


def build_parser() -> argparse.ArgumentParser:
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
        choices=(*variant_names(), "all"),
        help="annotate, export, finetune: the conversation template, one per data/prompts/*.toml "
        "with turns "
        "(Table V's rows); all writes every variant from one pass (default: the preset's "
        "annotate.variant, hcot)",
    )
    parser.add_argument(
        "--dataset",
        default=None,
        help=f"export: the dataset, one of {', '.join(TRAINING_KEYS)} (default the preset's "
        "annotate.export_dataset)",
    )
    parser.add_argument(
        "--weighting",
        default=None,
        choices=WEIGHTINGS,
        help="finetune: each sample's loss weight, 1 or the paper's w(c) (default the preset's "
        "finetune.weighting, confidence)",
    )
    parser.add_argument(
        "--history",
        type=int,
        default=None,
        help="finetune: the previous k actions written into the prompt (default the preset's "
        "finetune.history_actions, 4; 0 is the paper's prompt)",
    )
    parser.add_argument(
        "--blocked",
        action="store_true",
        default=None,
        help="finetune, reactive-finetune: write a forward step that came up short as "
        '"move_forward blocked" in the history line (finetune.history_blocked, default off)',
    )
    parser.add_argument("--out", default="runs", help="root folder of the outputs (default runs/)")
    parser.add_argument(
        "--force",
        action="store_true",
        help="rebuild the stage even if its manifest is current, discarding an interrupted run "
        "of it (demos and annotate otherwise resume it, or refuse if it was made with other "
        "inputs); with reproduce, every stage",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    start = time.perf_counter()
    try:
        base = get_preset(args.preset)  # inside the try: a bad $CLCOT_PRESET is one clear line
        preset = get_preset(base.name, seed=args.seed, splits=replace(base.splits, seed=args.seed))
        out = run_dir(preset, args.out)
        result = run_stage(args, preset, out)
    except (ValueError, NotImplementedError) as err:
        return _fail(str(err))
    except OSError as err:  # a read-only folder, a full disk, a file where a folder should be
        where = f": {err.filename}" if err.filename else ""
        return _fail(f"{args.stage} could not write its outputs{where} ({err.strerror or err})")
    except KeyboardInterrupt:
        return _fail(f"{args.stage} interrupted; rerun the same command to resume", code=130)
    print(json.dumps(result, indent=1))
    print(
        f"[{args.stage} on preset {preset.name}: {time.perf_counter() - start:.1f} s, "
        f"outputs in {out}/]"
    )
    return 0


def run_stage(args: argparse.Namespace, preset: Preset, out: Path) -> dict:
    """Run the stage the arguments name (annotate and export also take --variant, --dataset)."""
    variant = args.variant or preset.annotate.variant
    variants = variant_names() if variant == "all" else (variant,)
    if args.stage == "annotate":
        return pipeline.annotate(preset, out, variants, force=args.force)
    if args.stage == "export":
        dataset = args.dataset or preset.annotate.export_dataset
        return {v: str(pipeline.export(preset, out, v, dataset, args.force)) for v in variants}
    if args.stage == "finetune":
        options = {"variant": args.variant, "dataset": args.dataset, "weighting": args.weighting,
                   "history": args.history, "blocked": args.blocked}  # fmt: skip
        return pipeline.finetune(preset, out, **options, force=args.force)
    if args.stage == "reactive-finetune":
        options = {"variant": args.variant, "weighting": args.weighting, "history": args.history,
                   "blocked": args.blocked}  # fmt: skip
        return pipeline.reactive_finetune(preset, out, **options, force=args.force)
    return STAGES[args.stage](preset, out, force=args.force)


def _fail(message: str, code: int = 2) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
