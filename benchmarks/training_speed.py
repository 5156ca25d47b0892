"""How fast the compact VLM trains and acts on this CPU, measured in one run (issue 12, §9).

    python benchmarks/training_speed.py              # ~9 min; updates RESULTS.md
    python benchmarks/training_speed.py --no-record

1. **Matmul bound**: a float32 1024 x 1024 matmul on one thread, GFLOP/s: what this core can do.
2. **Training**: LoRA steps (batch 16, the `small` model) on `small`'s hcot samples when
   runs/small has them (synthetic conversations of the same length otherwise): samples/s, and the
   fraction of the matmul bound the model's FLOPs reach (a training step costs ~6 x parameters x
   tokens FLOPs with full weights; with LoRA the frozen weights get no weight gradient, ~4 x).
3. **Policy**: the multi-turn ChainPolicy's env-steps/s, batched (16, 64 and 128 environments'
   frames decoded together) and one environment's per-step latency, with the fine-tuned `small`
   model when runs/small has it (else the base model, whose answers run to the token cap:
   slower). Each beside the same policy through the model's own forward (`direct=False`, the
   path before issue 12 §5) in this run, and the matmul bound: the act's matmul FLOPs at the
   measured GFLOP/s. Attention reads the KV cache from memory, which no FLOP bound shows: the
   keys and values the act's attention read (`cache slots read`, counted by the policy) at the
   read bandwidth measured in this run (summing a 128 MB tensor) give a second bound, and the
   two added are what one thread could at best do if nothing else cost time.
4. **The cache's dtype**: the policy with keys and values stored as `policy.cache_dtype` says
   (float32) against the other choice (bfloat16: half the bytes attention reads), and how often
   each one's actions equal the model's own forward's (float32 throughout).
5. **Two threads, two processes**: the matmul and read bounds and batch 64 again with torch on
   both cores, and two processes of one thread each, each acting for a batch of 64 (what
   `policy.workers` does in closed loop; the §5 goal is "on 2 cores").
6. **Peak RSS** of this process (goal: under 2 GB for tiny and small).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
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


def policy_rows(
    preset, out: Path, batches: tuple[int, ...], bounds: tuple[float, float]
) -> tuple[list[tuple[str, str]], dict[int, float]]:
    """The policy (its fast path, training.decoding.CachedRows) against the same policy through
    the model's own forward and transformers' cache (`direct=False`, the path before issue 12
    §5: LoRA unmerged, every row at every step), on the same frames in this run; and against
    the matmul bound: the act's matmul FLOPs (counted by torch's profiler) at `bounds`' GFLOP/s,
    and the read bound (`bound_rows`). Also returns env-steps/s per batch size."""
    ours, before, which = _policies(preset, out)
    mine = preset.policy.cache_dtype
    other = "bfloat16" if mine == "float32" else "float32"
    alternative = _policies(preset, out, cache_dtype=other)[0]
    bound, rates = bounds[0], {}
    rows = [("policy model", which), ("policy fast path (decoding.CachedRows)", str(ours.direct)),
            ("policy cache dtype (policy.cache_dtype)", mine)]  # fmt: skip
    rng, same, same_other, total = np.random.default_rng(0), 0, 0, 0
    for b in (1, *batches):
        args = _batch(preset, b, rng)
        fast, ours_decisions = _seconds(ours, args, 5 if b == 1 else 3)
        slow, before_decisions = _seconds(before, args, 3 if b <= 16 else 2)
        alt, other_decisions = _seconds(alternative, args, 3)
        same += sum(x == y for x, y in zip(ours_decisions, before_decisions, strict=True))
        same_other += sum(x == y for x, y in zip(other_decisions, before_decisions, strict=True))
        total += b
        if b == 1:
            label, value = "one environment: ms per step", f"{fast * 1e3:.0f} vs {slow * 1e3:.0f}"
            cached = f"{fast * 1e3:.0f} vs {alt * 1e3:.0f}"
        else:
            label, value = f"batch {b}: env-steps/s", f"{b / fast:.1f} vs {b / slow:.1f}"
            cached = f"{b / fast:.1f} vs {b / alt:.1f}"
        rows.append((f"{label}, ours vs the model's own forward", f"{value} ({slow / fast:.1f}x)"))
        rows.append((f"{label}, ours ({mine} cache) vs a {other} cache (its speed-up)",
                     f"{cached} ({fast / alt:.2f}x)"))  # fmt: skip
        flops, rates[b] = _matmul_flops(ours, args) / b, b / fast
        at_bound = bound * 1e9 / flops
        rows.append((f"batch {b}: matmul MFLOP per env-step; env-steps/s at the matmul bound "
                     "(ours' fraction of it)",
                     f"{flops / 1e6:.0f}; {at_bound:.0f} ({b / fast / at_bound:.2f})"))  # fmt: skip
        rows += bound_rows(f"batch {b}", ours, args, b / fast, flops, bounds)
    rows.append((f"decisions equal to the model's own forward's: ours ({mine} cache); a {other} "
                 "cache", f"{same}/{total}; {same_other}/{total}"))  # fmt: skip
    cut = ours.counts["cut answers"] / max(1, ours.counts["steps"])
    rows.append(("answers cut at the token cap, per step", f"{cut:.2f}"))
    return rows, rates


def _batch(preset, b: int, rng) -> tuple:
    """act's arguments for `b` environments: random frames, one target and history."""
    frames = rng.integers(0, 255, (b, preset.camera.height, preset.camera.width, 3), np.uint8)
    return frames, ["sofa"] * b, [[1, 2]] * b


def _policies(preset, out: Path, **policy) -> tuple[ChainPolicy, ChainPolicy, str]:
    """(ours, the same through the model's own forward, which model): the fine-tuned `small`
    model when runs/small has it, else the base model; `policy` overrides preset.policy."""
    settings = replace(preset.policy, **policy)
    folder = stages.finetuned_folder(preset, out)
    if (folder / "training.json").is_file():
        model, tok, cfg = stages.load_finetuned(folder, out)
        which, history = f"fine-tuned ({folder.name})", cfg["history_actions"]
    else:
        model, tok = load_vlm(out / "models" / "base")
        which, history = "base (no stage 1 yet)", preset.finetune.history_actions
    ours = ChainPolicy(model, tok, "hcot", history, settings)
    before = ChainPolicy(model, tok, "hcot", history, settings, direct=False)
    return ours, before, which


def _seconds(policy: ChainPolicy, args: tuple, reps: int) -> tuple[float, list]:
    """Seconds per act, the best of `reps` after a warm-up (the machine is shared), and the
    decisions."""
    policy.act(*args)
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        decisions = policy.act(*args)
        times.append(time.perf_counter() - start)
    return min(times), decisions


MATMULS = {"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::conv2d"}


def _matmul_flops(policy: ChainPolicy, args: tuple) -> float:
    """FLOPs of the matrix products (and the patch convolution) of one act."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
        policy.act(*args)
    return float(sum(e.flops for e in prof.key_averages() if e.key in MATMULS))


def read_gbps(megabytes: int = 128, repeats: int = 20) -> float:
    """GB/s of reading a float32 tensor far larger than the caches (its sum)."""
    x = torch.ones(megabytes * 2**20 // 4)
    x.sum()
    start = time.perf_counter()
    for _ in range(repeats):
        x.sum()
    return x.numel() * 4 * repeats / (time.perf_counter() - start) / 1e9


def cache_bytes(policy: ChainPolicy, slots: float) -> float:
    """Bytes of keys and values attention reads for `slots` cache slots (every layer, in the
    policy's cache dtype)."""
    text = policy.model.config.text_config
    head = getattr(text, "head_dim", None) or text.hidden_size // text.num_attention_heads
    size = getattr(torch, policy.cfg.cache_dtype).itemsize
    return slots * text.num_hidden_layers * 2 * text.num_key_value_heads * head * size


def bound_rows(
    label: str, policy: ChainPolicy, args: tuple, rate: float, flops: float, bounds: tuple
) -> list[tuple[str, str]]:
    """The read bound and both bounds added, for one act of `args` at `rate` env-steps/s."""
    b, (gflops, gbps) = len(args[0]), bounds
    before = policy.counts["cache slots read"]
    policy.act(*args)
    read = cache_bytes(policy, (policy.counts["cache slots read"] - before) / b)
    at_read = gbps * 1e9 / read
    at_both = 1 / (flops / (gflops * 1e9) + read / (gbps * 1e9))
    return [(f"{label}: cache MB read per env-step; env-steps/s at the read bound; at the matmul "
             "and read bounds added (ours' fraction of it)",
             f"{read / 1e6:.1f}; {at_read:.0f}; {at_both:.0f} ({rate / at_both:.2f})")]  # fmt: skip


def two_thread_rows(preset, out: Path, one_thread_rate: float) -> list[tuple[str, str]]:
    """Batch 64 with torch on two threads, beside its two-thread bounds."""
    torch.set_num_threads(2)
    try:
        gflops, gbps = matmul_gflops(), read_gbps()
        ours, _, _ = _policies(preset, out)
        rng = np.random.default_rng(0)
        frames = rng.integers(0, 255, (64, preset.camera.height, preset.camera.width, 3), np.uint8)
        args = frames, ["sofa"] * 64, [[1, 2]] * 64
        seconds, _ = _seconds(ours, args, 3)
        flops = _matmul_flops(ours, args) / 64
        rows = [("two threads: matmul GFLOP/s; read GB/s", f"{gflops:.1f}; {gbps:.1f}"),
                ("two threads, batch 64: env-steps/s (one thread's)",
                 f"{64 / seconds:.1f} ({one_thread_rate:.1f})")]  # fmt: skip
        return rows + bound_rows(
            "two threads, batch 64", ours, args, 64 / seconds, flops, (gflops, gbps)
        )
    finally:
        torch.set_num_threads(1)


def two_process_rows(preset, out: Path, one_process_rate: float) -> list[tuple[str, str]]:
    """Two processes on the two cores, one thread each, each acting for its own batch of 64
    (what PolicyConfig.workers does in closed loop): their env-steps summed over the time both
    ran, started together after a warm-up."""
    ours, _, _ = _policies(preset, out)
    args = _batch(preset, 64, np.random.default_rng(0))
    context = mp.get_context("spawn")
    start = context.Barrier(2)
    with ProcessPoolExecutor(2, context, _worker_start, (ours, args, start)) as pool:
        spans = list(pool.map(_worker_acts, [3, 3]))
    steps = sum(n for n, _, _ in spans)
    seconds = max(end for _, _, end in spans) - min(begin for _, begin, _ in spans)
    return [("two processes (one thread each), batch 64 each: env-steps/s summed (one process's)",
             f"{steps / seconds:.1f} ({one_process_rate:.1f})")]  # fmt: skip


_WORKER: dict = {}


def _worker_start(policy: ChainPolicy, args: tuple, start) -> None:
    torch.set_num_threads(1)
    _WORKER.update(policy=policy, args=args, start=start)


def _worker_acts(reps: int) -> tuple[int, float, float]:
    policy, args = _WORKER["policy"], _WORKER["args"]
    policy.act(*args)  # warm-up: the cache buffers are allocated
    _WORKER["start"].wait()
    begin = time.time()  # wall clock: comparable across the two processes
    for _ in range(reps):
        policy.act(*args)
    return reps * len(args[0]), begin, time.time()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--no-record", action="store_true", help="print only")
    parser.add_argument("--steps", type=int, default=20, help="training steps timed")
    args = parser.parse_args()
    torch.set_num_threads(1)
    preset = ck.get_preset("small")
    out = ck.pipeline.run_dir(preset)
    bound, gbps = matmul_gflops(), read_gbps()
    rows = [("matmul bound, float32 1024^2, one thread: GFLOP/s", f"{bound:.1f}"),
            ("read bandwidth, 128 MB float32 sum, one thread: GB/s", f"{gbps:.1f}")]  # fmt: skip
    rows += training_rows(preset, out, args.steps, bound)
    if (out / "models" / "base" / "config.json").is_file():
        policy, rates = policy_rows(preset, out, (16, 64, 128), (bound, gbps))
        rows += policy + two_thread_rows(preset, out, rates[64])
        rows += two_process_rows(preset, out, rates[64])
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows.append(("peak RSS of this process", f"{peak:.0f} MB"))
    stamp = machine_stamp("one thread, small preset")
    publish("training_speed", "Training and policy speed", stamp, rows, not args.no_record)


if __name__ == "__main__":
    main()
