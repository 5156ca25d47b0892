"""Issue 12, §0: does a stage-1 model's own chain end in an action it can parse, on training frames?

    python benchmarks/chain_parse.py                    # every stage-1 model under runs/small
    python benchmarks/chain_parse.py runs/small:hcot-reactive-confidence-h4 \
        runs/b/small:hcot-reactive-confidence-h4b --no-record

Each argument is `<run folder>:<model folder name>` (a stage-1 output under <run>/models/);
none: every stage-1 model under runs/small/models/. Every
model answers the same frames: `--frames` samples spread over the QA samples of the first
argument's model (its qa/ folder, the `reactive-finetune` stage's; else the run's qa/hcot/), with
four forward moves as the history line (the reactive stage keeps no demonstration files to read
the real history from, and a fixed history keeps the rows comparable). It prints, per model, how
many action answers could not be parsed (the policy would take its fallback), how many answers
were cut at `policy.max_answer_tokens`, and how often the action equals the annotator's label.
Why: in closed loop the policy reads only its generated chain, so a model whose chains mix the
rounds scores 0 whatever it learned (RESULTS.md, "The fine-tuned policy in closed loop").
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
from results_file import machine_stamp, publish  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.core.actions import MOVE_FORWARD  # noqa: E402
from clcot_kit.hcot.qa import load_samples  # noqa: E402
from clcot_kit.training.closed_loop import policy_from_folder  # noqa: E402
from clcot_kit.training.collate import read_image  # noqa: E402


def probe_frames(run: Path, model: str, n: int):
    """`n` QA samples spread evenly over the model's own qa/ (or the run's hcot data)."""
    qa, samples_file = run / "models" / model / "qa", Path("samples.jsonl")
    if not (qa / samples_file).is_file():  # a `finetune` model: the run's hcot data
        qa, samples_file = run / "qa", Path("hcot") / "samples.jsonl"
    samples = load_samples(qa / samples_file)
    picked = [samples[i] for i in np.linspace(0, len(samples) - 1, n).astype(int)]
    return picked, np.stack([read_image(qa / s.image) for s in picked])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("models", nargs="*", help="<run folder>:<model folder name>")
    parser.add_argument("--frames", type=int, default=40, help="frames every model answers")
    parser.add_argument("--no-record", action="store_true")
    args = parser.parse_args()
    preset = ck.get_preset("small")
    specs = [(Path(m.split(":")[0]), m.split(":")[1]) for m in args.models] or [
        (ck.run_dir(preset), f.name)
        for f in sorted((ck.run_dir(preset) / "models").glob("*-h*"))
        if (f / "training.json").is_file()
    ]
    if not specs:
        raise SystemExit("no stage-1 model under runs/small/models: fine-tune one first")
    samples, frames = probe_frames(*specs[0], args.frames)
    targets, history = [s.target for s in samples], [[MOVE_FORWARD] * 4] * len(samples)
    rows = [("frames (of the first model's QA data)", str(len(samples)))]
    for run, model in specs:
        policy = policy_from_folder(preset, run / "models" / model, run)
        decisions = policy.act(frames, targets, history)
        unparsed = sum(not d.parsed for d in decisions)
        label = np.mean([d.action == s.action for d, s in zip(decisions, samples, strict=True)])
        rows.append((f"{_shown(run)}/{model}: unparsed; cut answers; action = label",
                     f"{unparsed}; {policy.counts['cut answers']}; {label:.2f}"))  # fmt: skip
    stamp = machine_stamp(f"one thread, policy.max_answer_tokens {preset.policy.max_answer_tokens}")
    publish("chain_parse", "Do the model's own chains parse?", stamp, rows, not args.no_record)


def _shown(run: Path) -> Path:
    """The run folder as RESULTS.md shows it: relative to here when it is under here (the default
    run folder is absolute, and a path of this machine says nothing to a reader)."""
    try:
        return run.resolve().relative_to(Path.cwd())
    except ValueError:
        return run


if __name__ == "__main__":
    main()
