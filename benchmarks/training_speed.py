"""How fast the compact VLM trains and acts on this CPU, measured in one run (issue 12, §9).

    python benchmarks/training_speed.py              # ~5 min; updates RESULTS.md
    python benchmarks/training_speed.py --no-record

1. **Matmul bound**: a float32 1024 x 1024 matmul on one thread, GFLOP/s: what this core can do.
2. **Training**: LoRA steps (batch 16, the `small` model) on `small`'s hcot samples when
   runs/small has them (synthetic conversations of the same length otherwise): samples/s, and the
   fraction of the matmul bound the model's FLOPs reach (a training step costs ~6 x parameters x
   tokens FLOPs with full weights; with LoRA the frozen weights get no weight gradient, ~4 x).
3. **Policy**: the multi-turn ChainPolicy's env-steps/s, batched (16 and 64 environments' frames
   decoded together) and one environment's per-step latency, with the fine-tuned `small` model
   when runs/small has it (else the base model, whose answers run to the token cap: slower).
4. **Peak RSS** of this process (goal: under 2 GB for tiny and small).
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from results_file import machine_stamp, publish  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.training import stages  # noqa: E402
from clcot_kit.training.chat import action_token_ids, questions  # noqa: E402
from clcot_kit.training.model import build_vlm, count_parameters, load_vlm  # noqa: E402
from clcot_kit.training.policy import ChainPolicy  # noqa: E402
from clcot_kit.training.run import RunSettings, train  # noqa: E402


def matmul_gflops(n: int = 1024, repeats: int = 20) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * n**3 * repeats / (time.perf_counter() - start) / 1e9


def training_examples(preset, out: Path, n: int):
    """(model, tokenizer, examples, source): small's base model and hcot samples if built."""
    base = out / "models" / "base"
    if (base / "config.json").is_file() and (out / "qa" / "datasets.json").is_file():
        model, tok, examples, _, _ = stages._prepare(preset, out)
        return model, tok, examples[:n], "runs/small hcot samples"
    from clcot_kit.training.examples import example
    from clcot_kit.training.model import image_placeholder
    from clcot_kit.training.tokenizer import build_tokenizer, build_vocabulary

    qs = questions("hcot", "sofa")
    answer = "I see a sofa on the left , about 2 . 8 m away ; a chair straight ahead . " * 2
    tok = build_tokenizer(build_vocabulary([*qs, answer]))
    model = build_vlm(preset.vlm, tok)
    conv = [
        t for q in qs for t in ({"from": "human", "value": q}, {"from": "gpt", "value": answer})
    ]
    conv[-1]["value"] = "move_forward"
    frame = np.zeros((preset.camera.height, preset.camera.width, 3), np.uint8)
    ex = example(tok, conv, image_placeholder(model.config), frame, 0.7)
    return stages.add_lora(model, preset.finetune), tok, [ex] * n, "synthetic (runs/small absent)"


def training_rows(preset, out: Path, steps: int, bound: float) -> list[tuple[str, str]]:
    batch = preset.finetune.batch_size
    model, tok, examples, source = training_examples(preset, out, batch * (steps + 1))
    tokens = float(np.mean([len(e["input_ids"]) for e in examples]))
    settings = RunSettings(steps, batch, 1e-3, 0, 0.0, 0, save_steps=10**9, logging_steps=10**9)
    with tempfile.TemporaryDirectory() as tmp:
        result = train(model, examples, settings, Path(tmp), tok.pad_token_id,
                       action_ids=action_token_ids(tok), weighting="confidence")  # fmt: skip
    timing = result["timing"]
    per_s = timing["train_samples_per_second"]
    n_params = count_parameters(model)
    flops = 4 * n_params * tokens * per_s / 1e9
    return [
        ("training data", source),
        ("model parameters (trainable LoRA)", f"{n_params:,} ({count_parameters(model, True):,})"),
        ("tokens per sample (mean, image tokens included)", f"{tokens:.0f}"),
        ("LoRA training, batch 16: samples/s", f"{per_s:.1f} ({batch / per_s:.2f} s per step)"),
        ("model GFLOP/s (4 x params x tokens per sample)", f"{flops:.2f}"),
        ("fraction of the matmul bound", f"{flops / bound:.3f}"),
    ]


def policy_rows(preset, out: Path, batches: tuple[int, ...]) -> list[tuple[str, str]]:
    folder = stages.finetuned_folder(preset, out)
    if (folder / "training.json").is_file():
        model, tok, cfg = stages.load_finetuned(folder, out)
        which, history = f"fine-tuned ({folder.name})", cfg["history_actions"]
    else:
        model, tok = load_vlm(out / "models" / "base")
        which, history = "base (no stage 1 yet)", preset.finetune.history_actions
    policy = ChainPolicy(model, tok, "hcot", history, preset.policy)
    rng = np.random.default_rng(0)
    rows = [("policy model", which)]
    for b in (1, *batches):
        frames = rng.integers(0, 255, (b, preset.camera.height, preset.camera.width, 3), np.uint8)
        policy.act(frames, ["sofa"] * b, [[1, 2]] * b)  # warm-up
        start, reps = time.perf_counter(), 3 if b > 1 else 5
        for _ in range(reps):
            policy.act(frames, ["sofa"] * b, [[1, 2]] * b)
        seconds = (time.perf_counter() - start) / reps
        label = "one environment: latency per step" if b == 1 else f"batch {b}: env-steps/s"
        rows.append((label, f"{seconds * 1000:.0f} ms" if b == 1 else f"{b / seconds:.1f}"))
    cut = policy.counts["cut answers"] / max(1, policy.counts["steps"])
    rows.append(("answers cut at the token cap, per step", f"{cut:.2f}"))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--no-record", action="store_true", help="print only")
    parser.add_argument("--steps", type=int, default=20, help="training steps timed")
    args = parser.parse_args()
    torch.set_num_threads(1)
    preset = ck.get_preset("small")
    out = ck.pipeline.run_dir(preset)
    bound = matmul_gflops()
    rows = [("matmul bound, float32 1024^2, one thread: GFLOP/s", f"{bound:.1f}")]
    rows += training_rows(preset, out, args.steps, bound)
    if (out / "models" / "base" / "config.json").is_file():
        rows += policy_rows(preset, out, (16, 64))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows.append(("peak RSS of this process", f"{peak:.0f} MB"))
    stamp = machine_stamp("one thread, small preset")
    publish("training_speed", "Training and policy speed", stamp, rows, not args.no_record)


if __name__ == "__main__":
    main()
