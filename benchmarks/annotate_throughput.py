"""Annotation throughput: H-CoT samples annotated per second, per answerer backend.

    make bench                      # runs this, updates RESULTS.md
    python benchmarks/annotate_throughput.py --no-record

Runs the hidden H-CoT pass (`clcot_kit.hcot.datasets.annotate_demo`, one (step, notes) per sample)
over the kept steps of the first cleaned HD-70k demonstrations of the `small` preset, once per
backend, on the same demonstrations and steps, in this process with one thread:

1. default: simulated detector (P1) + co-occurrence statistics (P2/P3/L1) + rule planner (L2);
2. P2/P3/L1 answered by the MiniLM sentence embedding (its tables are built once; the one-off
   model load + encode is timed apart, it is not part of a sample);
3. P2/P3/L1 answered by the generator's own prior (the upper bound of the knowledge rounds);
4. P1 = truth: perfect detections, so the detector's error model is left out;
5. a transformers model on P2 and L2 (`hf_backend.save_tiny_causal_lm`, random weights): two
   model answers per sample, far slower, so only the first samples of the same list.

Each fast backend is timed REPEATS times, interleaved, and the best pass is reported: on a shared
machine the best pass is the one least disturbed by other processes (the spread is printed too).

And the cost of one sample split into parts, "ours against a bound", on the same poses: rendering
the frame alone (`world.camera.render`) is the floor an annotation cannot go below; render +
`detector.ground_truth` adds the truth every round is graded against; the full default pass adds
the rounds; writing a sample (make_sample + its JSON line + the frame's PNG) is what a dataset file
adds (in memory). Ratios over the bare render say what each stage costs. Last, `annotate_folder`
(the annotate stage's work) end to end on the same demonstrations into a temporary folder: what
`python -m clcot_kit annotate` achieves with its files written (PNGs, samples, InternVL export;
worlds already built). One-off costs are timed apart: counting co-occurrence, importing torch,
loading MiniLM, the tiny LM.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import itertools
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before torch is imported (by hf_backend, MiniLM)
os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing may download

from results_file import machine_stamp, publish, source_stamp  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.core.config import Preset  # noqa: E402
from clcot_kit.demos.cleaning import clean  # noqa: E402
from clcot_kit.demos.collect import collect_file, raw_tasks  # noqa: E402
from clcot_kit.demos.files import load_demos, save_demos  # noqa: E402
from clcot_kit.demos.record import Demo  # noqa: E402
from clcot_kit.hcot import prompts as pr  # noqa: E402
from clcot_kit.hcot.annotate import select_steps  # noqa: E402
from clcot_kit.hcot.datasets import (  # noqa: E402
    annotate_demo,
    annotate_folder,
    build_knowledge,
    make_annotator,
    make_sample,
    png_bytes,
)
from clcot_kit.hcot.detector import ground_truth  # noqa: E402
from clcot_kit.sim.world import get_world  # noqa: E402

SAMPLES = 400  # kept steps per fast backend: ~1-2 s a pass at ~300 samples/s
MODEL_SAMPLES = 40  # the transformers backend: 2 answers of up to 48 tokens each per sample
REPEATS = 3  # passes per fast backend, interleaved; the best is reported
FALLBACK_TASKS = 12  # raw demonstrations collected when no cleaned set exists (~10 s)

BACKENDS = {  # name -> (what answers, AnnotateConfig overrides)
    "default": ("detector + co-occurrence + planner", {}),
    "embedding": ("P2/P3/L1 = MiniLM tables", dict.fromkeys(("p2", "p3", "l1"), "embedding")),
    "prior": ("P2/P3/L1 = the generator's prior", dict.fromkeys(("p2", "p3", "l1"), "prior")),
    "truth": ("P1 = perfect detections", {"p1": "truth"}),
}
DEFAULT = next(iter(BACKENDS))


def with_annotate(preset: Preset, **overrides: str) -> Preset:
    return dataclasses.replace(preset, annotate=dataclasses.replace(preset.annotate, **overrides))


# ---- the demonstrations --------------------------------------------------------------------------
def benchmark_demos(
    preset: Preset, path: Path, scratch: Path, n_samples: int
) -> tuple[list[Demo], str]:
    """The first cleaned demonstrations whose kept steps reach `n_samples`, and where they came
    from. Without a cleaned file, a few raw ones are collected into `scratch` and cleaned (defects
    removed, no balancing), so the benchmark runs on a fresh checkout too."""
    source = f"{path.parent.name}/{path.name}"
    if path.is_file():
        demos = load_demos(path)
    else:
        source = f"{FALLBACK_TASKS} raw train demos collected here, cleaned"
        print(f"{path} is missing: collecting {FALLBACK_TASKS} raw demonstrations to clean")
        human, _ = raw_tasks(preset, "train")
        raw = scratch / "raw" / "train.jsonl"
        collect_file(preset, human[:FALLBACK_TASKS], raw, "benchmark demos", workers=1)
        demos = clean(load_demos(raw), preset, balance=False).kept
    if not demos:
        raise SystemExit(f"no demonstrations to annotate (from {path})")
    chosen, total = [], 0
    for demo in demos:
        chosen.append(demo)
        total += len(kept_steps(demo, preset))
        if total >= n_samples:
            break
    return chosen, source


def kept_steps(demo: Demo, preset: Preset) -> list[int]:
    cfg = preset.annotate
    return select_steps(demo.actions, cfg.keep_forward_every, cfg.keep_turn_every)


def kept_poses(demos: list[Demo], preset: Preset) -> list[tuple[Demo, tuple]]:
    """(demo, pose) of every kept step, in annotation order."""
    return [(d, d.poses[t]) for d in demos for t in kept_steps(d, preset)]


# ---- timing the hidden pass ----------------------------------------------------------------------
def annotate_pass(annotator, demos: list[Demo], preset: Preset, limit: int | None = None) -> tuple:
    """Seconds for one annotation pass over the demos' kept steps (the first `limit` of them),
    and the notes, in order."""
    steps = itertools.chain.from_iterable(annotate_demo(annotator, d, preset) for d in demos)
    start = time.perf_counter()
    notes = [n for _, n in itertools.islice(steps, limit)]
    return time.perf_counter() - start, notes


def fingerprint(notes: list) -> list:
    """What a repeated pass must reproduce exactly: every answer sentence and confidence."""
    return [(n.answers, n.confidence, n.alignment) for n in notes]


def time_interleaved(preset: Preset, demos: list[Demo], knowledge: dict, scratch: Path) -> dict:
    """REPEATS rounds of: one pass per fast backend, then each part of a sample (part_jobs), so
    every figure sees the same machine load. Seconds per pass, the default's notes, and whether
    every pass of a backend gave the same answers."""
    annotators = {
        name: make_annotator(with_annotate(preset, **overrides), scratch, knowledge)
        for name, (_, overrides) in BACKENDS.items()
    }
    seconds: dict[str, list[float]] = {}
    prints: dict[str, list] = {name: [] for name in BACKENDS}
    notes: dict[str, list] = {}
    parts: dict = {}
    for _ in range(REPEATS):
        for name, annotator in annotators.items():
            spent, notes[name] = annotate_pass(annotator, demos, preset)
            seconds.setdefault(name, []).append(spent)
            prints[name].append(fingerprint(notes[name]))
        parts = parts or part_jobs(preset, demos, notes["default"])
        for name, job in parts.items():
            seconds.setdefault(name, []).append(_timed(job))
    return {
        "seconds": seconds,
        "samples": len(notes["default"]),
        "same": all(p == ps[0] for ps in prints.values() for p in ps),
    }


def one_off_costs(preset: Preset, scratch: Path) -> tuple[dict, dict[str, float]]:
    """Every knowledge source, built once into a fresh cache folder, with the seconds each took
    (the embedding: loading MiniLM + encoding the tables), and importing torch before it, a cost
    the first torch user of a process pays (here nothing else has imported it yet)."""
    start = time.perf_counter()
    importlib.import_module("torch")
    knowledge, seconds = {}, {"torch_import": time.perf_counter() - start}
    for name in ("cooccurrence", "embedding", "prior"):
        start = time.perf_counter()
        knowledge.update(build_knowledge(preset, scratch, (name,)))
        seconds[name] = time.perf_counter() - start
    start = time.perf_counter()
    build_knowledge(preset, scratch, ("embedding",))  # now from the JSON cache
    seconds["embedding_cached"] = time.perf_counter() - start
    return knowledge, seconds


def time_transformers(preset: Preset, demos: list[Demo], knowledge: dict, scratch: Path) -> dict:
    """The tiny random-weight LM answering P2 and L2 over the first MODEL_SAMPLES samples."""
    from clcot_kit.hcot.hf_backend import save_tiny_causal_lm  # torch loads only here

    start = time.perf_counter()
    folder = save_tiny_causal_lm(scratch / "tiny_lm")
    build = time.perf_counter() - start
    model_preset = with_annotate(
        preset, p2="transformers", l2="transformers", model_path=str(folder)
    )
    start = time.perf_counter()
    annotator = make_annotator(model_preset, scratch, knowledge)
    load = time.perf_counter() - start
    annotate_pass(annotator, demos, model_preset, limit=2)  # warm-up: lazy init, first generate
    seconds, notes = annotate_pass(annotator, demos, model_preset, limit=MODEL_SAMPLES)
    model = annotator.model.model
    return {
        "seconds": seconds,
        "samples": len(notes),
        "build": build,
        "load": load,
        "params": sum(p.numel() for p in model.parameters()),
        "bytes": sum(f.stat().st_size for f in folder.iterdir()),
    }


# ---- the parts of one sample ---------------------------------------------------------------------
def _timed(run) -> float:
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def part_jobs(preset: Preset, demos: list[Demo], default_notes: list) -> dict:
    """Callables that each go over the same poses once: render only, render + ground truth, and
    writing a sample in memory (make_sample + JSON line + PNG bytes of the frame)."""
    poses = kept_poses(demos, preset)
    worlds = {d.scene_id: get_world(d.scene_id, preset) for d, _ in poses}
    min_area = preset.detector.min_area

    def render() -> None:
        for demo, pose in poses:
            worlds[demo.scene_id].camera.render(*pose)

    def render_truth() -> None:
        for demo, pose in poses:
            world = worlds[demo.scene_id]
            ground_truth(world.camera.render(*pose), world.scene, min_area)

    frames = [worlds[d.scene_id].camera.render(*pose).rgb for d, pose in poses]
    steps = [t for d in demos for t in kept_steps(d, preset)]
    template = pr.load_template(preset.annotate.variant)

    def write() -> None:
        for (demo, _), step, notes, rgb in zip(poses, steps, default_notes, frames, strict=True):
            make_sample(notes, demo, step, template).to_json_line()
            png_bytes(rgb)

    return {"render": render, "render_truth": render_truth, "write": write}


def time_end_to_end(preset: Preset, demos: list[Demo], scratch: Path) -> dict:
    """`annotate_folder` (hcot variant, one dataset: the benchmark's demos) into a fresh folder:
    seconds and samples written; and, timed apart, the annotator set-up it pays first."""
    out = scratch / "end_to_end"
    save_demos(out / "demos" / "clean" / "hd70k.jsonl", demos)
    e2e_preset = with_annotate(preset, datasets=("hd70k",), export_dataset="hd70k")
    setup = _timed(lambda: make_annotator(e2e_preset, scratch / "setup"))
    start = time.perf_counter()
    # the stage's work without its checks (the stage itself refuses a clean folder it did not
    # see made: no demos manifest upstream), timed the same way as before issue 10
    variants = (e2e_preset.annotate.variant,)
    summary = annotate_folder(e2e_preset, out / "demos" / "clean", out / "qa", variants)
    seconds = time.perf_counter() - start
    samples = summary[e2e_preset.annotate.variant]["samples"]["hd70k"]
    return {"seconds": seconds, "samples": samples, "setup": setup}


# ---- the table -----------------------------------------------------------------------------------
def backend_rows(timed: dict, model: dict) -> list[tuple[str, str]]:
    n, rows = timed["samples"], []
    for name, (label, _) in BACKENDS.items():
        low, high = n / max(timed["seconds"][name]), n / min(timed["seconds"][name])
        rows.append(
            (f"{name} ({label}): samples/s", f"{high:,.0f} (passes {low:,.0f}-{high:,.0f})")
        )
    default_rate = n / min(timed["seconds"][DEFAULT])
    for name in BACKENDS:
        if name != DEFAULT:
            rate = n / min(timed["seconds"][name])
            rows.append((f"ratio {name} / default", f"{rate / default_rate:.2f}"))
    rate, size = model["samples"] / model["seconds"], model["bytes"] / 1e6
    same = "yes" if timed["same"] else "NO"
    return rows + [
        (f"transformers on P2 + L2 ({model['samples']} samples): samples/s", f"{rate:.2f}"),
        ("transformers on P2 + L2: model answers/s (2 per sample)", f"{2 * rate:.2f}"),
        ("ratio transformers / default", f"{rate / default_rate:.4f}"),
        ("tiny LM: parameters / files on disk", f"{model['params']:,} / {size:.2f} MB"),
        ("tiny LM: build + save, s", f"{model['build']:.2f}"),
        ("tiny LM: load as answerer (make_annotator), s", f"{model['load']:.2f}"),
        (f"same answers and confidences in all {REPEATS} passes", same),
    ]


def part_rows(timed: dict, one_off: dict, e2e: dict) -> list[tuple[str, str]]:
    n = timed["samples"]
    ms = {k: 1000 * min(v) / n for k, v in timed["seconds"].items()}  # best pass, per sample
    ms["e2e"] = 1000 * e2e["seconds"] / e2e["samples"]
    e2e_rate = e2e["samples"] / e2e["seconds"]
    return [
        ("render only (world.camera.render), ms per sample", f"{ms['render']:.3f}"),
        ("render + detector.ground_truth, ms per sample", f"{ms['render_truth']:.3f}"),
        ("full default pass, ms per sample", f"{ms['default']:.3f}"),
        ("write a sample in memory (make_sample + JSON line + PNG), ms", f"{ms['write']:.3f}"),
        ("ratio render + ground truth / render", f"{ms['render_truth'] / ms['render']:.2f}"),
        ("ratio default pass / render", f"{ms['default'] / ms['render']:.2f}"),
        ("ratio write / render", f"{ms['write'] / ms['render']:.2f}"),
        (f"run_annotation end to end ({e2e['samples']} samples, files written): samples/s",
         f"{e2e_rate:,.0f}"),
        ("run_annotation, ms per sample", f"{ms['e2e']:.3f}"),
        ("ratio run_annotation / (default pass + write)",
         f"{ms['e2e'] / (ms['default'] + ms['write']):.2f}"),
        ("one-off: co-occurrence counted from the training scenes (first time), s",
         f"{one_off['cooccurrence']:.2f}"),
        ("one-off: make_annotator inside run_annotation (scenes cached by then), s",
         f"{e2e['setup']:.3f}"),
        ("one-off: import torch (first torch user of a process), s",
         f"{one_off['torch_import']:.2f}"),
        ("one-off: MiniLM load + encode tables (torch already imported), s",
         f"{one_off['embedding']:.2f}"),
        ("one-off: embedding tables read from the JSON cache, s",
         f"{one_off['embedding_cached']:.3f}"),
    ]  # fmt: skip


def measure(preset: Preset, demos_path: Path) -> list[tuple[str, str]]:
    """Run every measurement in a temporary folder; the table rows."""
    with tempfile.TemporaryDirectory(prefix="annotate_bench_") as tmp:
        scratch = Path(tmp)
        demos, source = benchmark_demos(preset, demos_path, scratch, SAMPLES)
        knowledge, one_off = one_off_costs(preset, scratch)
        warm = make_annotator(preset, scratch, knowledge)
        annotate_pass(warm, demos, preset, limit=20)  # warm up: worlds built, numba compiled
        timed = time_interleaved(preset, demos, knowledge, scratch)
        model = time_transformers(preset, demos, knowledge, scratch)
        e2e = time_end_to_end(preset, demos, scratch)
    counts = f"{len(demos)} / {len({d.scene_id for d in demos})} / {timed['samples']}"
    return [
        ("demonstrations from", source),
        ("demos / scenes / samples per pass", counts),
        *backend_rows(timed, model),
        *part_rows(timed, one_off, e2e),
    ]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--no-record", action="store_true", help="print only; keep RESULTS.md")
    parser.add_argument(
        "--demos", type=Path, help="cleaned demos JSONL (default: small's clean/hd70k.jsonl)"
    )
    args = parser.parse_args()
    load_before, sources_before = os.getloadavg()[0], source_stamp()
    preset = ck.get_preset("small")
    demos_path = args.demos or ck.pipeline.run_dir(preset) / "demos" / "clean" / "hd70k.jsonl"
    start = time.perf_counter()
    rows = measure(preset, demos_path)
    edited = sorted(k for k, v in source_stamp().items() if sources_before.get(k) != v)
    rows.append(("clcot_kit modules edited during the run", ", ".join(edited) or "none"))
    stamp = machine_stamp(
        f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}, preset small "
        f"({preset.camera.height}x{preset.camera.width} RGB-D), best of {REPEATS} passes, "
        f"1-min load average at start {load_before:.2f}, after {os.getloadavg()[0]:.2f}, "
        f"whole script {time.perf_counter() - start:.0f} s"
    )
    publish("annotate_throughput", "Annotation throughput", stamp, rows, not args.no_record)


if __name__ == "__main__":
    main()
