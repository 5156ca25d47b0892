"""How learnable the searcher's action is from what the policy sees (issue 12, section 0), on small.

    python benchmarks/learnability.py                        # all parts (~25 min); records
    python benchmarks/learnability.py --part offline         # ~9 min: train, held-out table, save
    python benchmarks/learnability.py --part closed          # closed loop of the saved models
    python benchmarks/learnability.py --part closed --policies "imitate forward,+actions"
    python benchmarks/learnability.py --part k-sweep         # ~9 min: +actions at k = 1, 2, 4, 6
    python benchmarks/learnability.py --quick --no-record    # a smaller run (2 epochs, 5 val/house)

Offline: the hcot samples of hd70k (the label is the human-like searcher's action), split by scene
(`learnability.held_out_scenes`: house_011-013 held out), one classifier per input set
(`learnability_models.INPUT_SETS`) trained the same way, the majority class and a lookup on the
last k actions; per predictor the held-out accuracy (95% interval resampling held-out demos),
balanced accuracy, per-class recall and precision; the confusion matrices go to
runs/small/learnability/study/ as JSON and a picture. Closed loop: each classifier without the chain
(the chain is written by the annotator, which reads the simulator), "imitate forward" and the
lookup, on the 187 valid val starts of `prior_study.study_episodes` under the 500-step limit: SR
and SPL with 95% bootstrap intervals. `--part closed` reads the models `--part offline` saved and
records the whole section; each policy's records are kept, so `--policies` can split the closed
loop into runs of under 10 minutes, and the section is recorded once every policy is measured.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from results_file import machine_stamp, publish  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.core.actions import ACTION_NAMES  # noqa: E402
from clcot_kit.core.io import write_atomic  # noqa: E402
from clcot_kit.core.runs import run_dir  # noqa: E402
from clcot_kit.demos import prior_study as ps  # noqa: E402
from clcot_kit.sim.metrics import summarize  # noqa: E402
from clcot_kit.training import learnability as lb  # noqa: E402
from clcot_kit.training import learnability_models as lm  # noqa: E402
from clcot_kit.training import plots  # noqa: E402

LOOKUP_K = 4
"""The lookup baseline's history length: the same k as the input sets."""
SWEEP_K = (1, 2, 4, 6)


def fmt_classes(values: np.ndarray) -> str:
    return " / ".join("-" if np.isnan(v) else f"{v:.2f}" for v in values)


def report_rows(name: str, rep: lb.ClassReport, extra: str = "") -> list[tuple[str, str]]:
    acc = f"{rep.accuracy:.3f} [{rep.accuracy_low:.3f}, {rep.accuracy_high:.3f}]"
    return [
        (
            f"{name}: held-out accuracy [95%] / balanced{extra}",
            f"{acc} / {rep.balanced_accuracy:.3f}",
        ),
        (f"{name}: recall per class", fmt_classes(rep.recall)),
        (f"{name}: precision per class", fmt_classes(rep.precision)),
    ]


def train_and_report(table, train, held, inputs, cfg, majority, out: Path | None):
    model = lm.fit(table, train, inputs, cfg)
    rep = lb.class_report(
        table.labels[held],
        lm.predict(model, table, held).argmax(1),
        table.demo_ids[held],
        majority,
    )
    train_acc = float(np.mean(lm.predict(model, table, train).argmax(1) == table.labels[train]))
    if out is not None:
        lm.save_classifier(model, out / "models" / f"{slug(inputs.name)}.pt")
    extra = f" (train acc {train_acc:.3f}, {model.train_seconds:.0f} s)"
    return rep, report_rows(inputs.name, rep, extra)


def slug(name: str) -> str:
    return name.replace("+", "plus_").replace(" ", "_").replace("=", "")


def setup(args, preset: ck.Preset) -> tuple:
    """(table, train rows, held-out rows, majority class, training config, header rows)."""
    table = lb.load_table(run_dir(preset))
    held_scenes = lb.held_out_scenes(table.scenes)
    train, held = lb.split_by_scene(table, held_scenes)
    majority = lb.majority_class(table.labels[train])
    cfg = lm.TrainConfig(epochs=2 if args.quick else lm.TrainConfig.epochs, seed=preset.seed)
    rows = [
        ("held-out scenes / train scenes", f"{', '.join(held_scenes)} / "
         f"{len(set(table.scenes.tolist())) - len(held_scenes)}"),
        ("samples train / held-out", f"{len(train):,} / {len(held):,}"),
        ("classes (stop / forward / left / right / up / down): held-out support",
         " / ".join(str(n) for n in np.bincount(table.labels[held], minlength=6))),
        ("training: epochs, batch, lr", f"{cfg.epochs}, {cfg.batch_size}, {cfg.lr:g} (AdamW)"),
    ]  # fmt: skip
    return table, train, held, majority, cfg, rows


def lookup_report(table, train, held, majority: int, k: int) -> lb.ClassReport:
    look = lb.LookupBaseline(k).fit(table.prev_actions[train], table.labels[train])
    pred = look.predict(table.prev_actions[held])
    return lb.class_report(table.labels[held], pred, table.demo_ids[held], majority)


def offline(args, preset: ck.Preset, out: Path) -> list[tuple[str, str]]:
    """Baselines and one classifier per input set; saves the models and the rows."""
    start = time.perf_counter()
    for stale in (out / "closed").glob("*.json"):  # closed-loop records of the old models
        stale.unlink()
    table, train, held, majority, cfg, rows = setup(args, preset)
    y, groups = table.labels[held], table.demo_ids[held]
    reports = {"majority": lb.class_report(y, np.full(len(y), majority), groups, majority)}
    rows += report_rows(f"majority ({ACTION_NAMES[majority]})", reports["majority"])
    reports[f"lookup k={LOOKUP_K}"] = lookup_report(table, train, held, majority, LOOKUP_K)
    rows += report_rows(f"lookup on last {LOOKUP_K} actions", reports[f"lookup k={LOOKUP_K}"])
    for inputs in lm.INPUT_SETS:
        reports[inputs.name], new = train_and_report(table, train, held, inputs, cfg, majority, out)
        rows += new
        print(*new, sep="\n", flush=True)
    rows.append(("offline part, s", f"{time.perf_counter() - start:.0f}"))
    save_offline(out, reports, rows, args)
    return rows


def k_sweep(args, preset: ck.Preset, out: Path) -> list[tuple[str, str]]:
    """The lookup and the +actions classifier at k = 1, 2, 4, 6 (k = 4 is the main +actions)."""
    start = time.perf_counter()
    table, train, held, majority, cfg, _ = setup(args, preset)
    rows = []
    for k in SWEEP_K:
        rep = lookup_report(table, train, held, majority, k)
        rows.append((f"k sweep: lookup k={k}: held-out accuracy / balanced",
                     f"{rep.accuracy:.3f} / {rep.balanced_accuracy:.3f}"))  # fmt: skip
    for k in SWEEP_K:
        inputs = lm.InputSet(f"k sweep: +actions k={k}", k_actions=k)
        rows += train_and_report(table, train, held, inputs, cfg, majority, None)[1][:2]
        print(*rows[-2:], sep="\n", flush=True)
    rows.append(("k sweep part, s", f"{time.perf_counter() - start:.0f}"))
    write_atomic(out / "k_sweep.json", json.dumps({"rows": rows, "quick": args.quick}, indent=1))
    return rows


def save_offline(out: Path, reports: dict, rows: list, args) -> None:
    """The confusion matrices as JSON and a picture, the table rows for `--part closed`."""
    dump = {
        name: {"confusion": r.confusion.tolist(), "accuracy": r.accuracy}
        for name, r in reports.items()
    }
    write_atomic(out / "confusions.json", json.dumps(dump, indent=1))
    write_atomic(out / "offline.json", json.dumps({"rows": rows, "quick": args.quick}, indent=1))
    shown = {n: r for n, r in reports.items() if n in {s.name for s in lm.INPUT_SETS}}
    plots.plot_confusions({"lookup k=4": reports[f"lookup k={LOOKUP_K}"], **shown}).savefig(
        out / "confusions.png", dpi=120
    )
    plots.plot_accuracy(
        {k: v for k, v in reports.items() if "k=" not in k or k == "lookup k=4"}
    ).savefig(out / "accuracy.png", dpi=120)


def policies(preset: ck.Preset, out: Path) -> list:
    """Imitate forward, the lookup, and each saved classifier that has a closed-loop version."""
    table = lb.load_table(run_dir(preset))
    train, _ = lb.split_by_scene(table, lb.held_out_scenes(table.scenes))
    look = lb.LookupBaseline(LOOKUP_K).fit(table.prev_actions[train], table.labels[train])
    found = [lm.ForwardPolicy(), lm.LookupPolicy(look)]
    for inputs in lm.INPUT_SETS:
        if not inputs.chain:
            found.append(
                lm.ClassifierPolicy(lm.load_classifier(out / "models" / f"{slug(inputs.name)}.pt"))
            )
    return found


def closed(args, preset: ck.Preset, out: Path) -> tuple[list[tuple[str, str]], list[str]]:
    """(rows, names of policies not measured yet). A policy's records are saved as it finishes
    and read back on the next run, so the closed loop can be measured in several runs of under
    10 minutes (`--policies`)."""
    episodes = ps.study_episodes(preset, "val")
    if args.quick:
        episodes = ps.first_per_scene(episodes, 5)
    rows = [("closed loop: val episodes (houses), greedy actions",
             f"{len(episodes)} ({len({e.scene_id for e in episodes})})")]  # fmt: skip
    missing = []
    for policy in policies(preset, out):
        path = out / "closed" / f"{slug(policy.name)}.json"
        if path.is_file():
            done = json.loads(path.read_text())
        elif args.policies is None or policy.name in args.policies.split(","):
            start = time.perf_counter()
            done = {"records": lm.closed_loop(preset, policy, episodes)}
            done["seconds"] = time.perf_counter() - start
            write_atomic(path, json.dumps(done))
        else:
            missing.append(policy.name)
            continue
        rows += closed_rows(policy.name, done, preset)
        print(*rows[-2:], sep="\n", flush=True)
    return rows, missing


def closed_rows(name: str, done: dict, preset: ck.Preset) -> list[tuple[str, str]]:
    records, seconds = done["records"], done["seconds"]
    s = summarize(records, ("success", "spl"), seed=preset.seed).metrics
    stopped = np.mean([r["steps"] < preset.task.max_steps for r in records])
    steps = sum(r["steps"] for r in records)
    return [
        (f"closed loop {name}: SR / SPL (%) [95%]", f"{cell(s['success'])} / {cell(s['spl'])}"),
        (f"closed loop {name}: called stop (%), mean steps, s (env steps/s)",
         f"{100 * stopped:.1f}, {steps / len(records):.0f}, {seconds:.0f} ({steps / seconds:.0f})"),
    ]  # fmt: skip


def cell(m) -> str:
    return f"{100 * m.mean:.1f} [{100 * m.low:.1f}, {100 * m.high:.1f}]"


def saved_rows(out: Path, name: str) -> list[tuple[str, str]]:
    path = out / f"{name}.json"
    return [tuple(r) for r in json.loads(path.read_text())["rows"]] if path.is_file() else []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-record", action="store_true", help="print only")
    parser.add_argument("--part", choices=("all", "offline", "k-sweep", "closed"), default="all")
    parser.add_argument("--quick", action="store_true", help="2 epochs, 5 val episodes per house")
    parser.add_argument("--policies", help="closed loop: only these (comma-separated names)")
    args = parser.parse_args()
    preset = ck.get_preset("small")
    out = run_dir(preset) / "learnability" / ("study-quick" if args.quick else "study")
    if args.part in ("offline", "k-sweep"):
        rows = (offline if args.part == "offline" else k_sweep)(args, preset, out)
        print(*rows, sep="\n")
        print(f"{args.part} part saved in {out}; --part closed measures the closed loop, records")
        return
    rows = offline(args, preset, out) if args.part == "all" else saved_rows(out, "offline")
    rows += saved_rows(out, "k_sweep")
    closed_part, missing = closed(args, preset, out)
    rows += closed_part
    if missing:
        print(f"not measured yet: {', '.join(missing)} (--policies); nothing recorded")
        return
    stamp = machine_stamp(
        f"preset small{' (--quick)' if args.quick else ''}, seed {preset.seed}, 1 thread, "
        f"frames {lb.DEFAULT_SIZE}x{lb.DEFAULT_SIZE}; "
        "classes are stop / forward / left / right / up / down"
    )
    publish("learnability", "Learnability of the action label", stamp, rows, not args.no_record)


if __name__ == "__main__":
    main()
