"""The fine-tuned CL-CoTNav policy in closed loop on `small`'s novel scenes (issue 12, §0's goal).

    python benchmarks/policy_closed_loop.py                     # the models under runs/small/models
    python benchmarks/policy_closed_loop.py --per-scene 5 --no-record
    python benchmarks/policy_closed_loop.py --out runs/b           # the models under runs/b/small

Plays each fine-tuned stage-1 model found under runs/small/models/ (its multi-turn chain, batched,
clcot_kit.training.closed_loop) and the human-like searcher on the same validation episodes (the
val demonstrations' valid starts, the first `--per-scene` of each novel scene), and prints SR / SPL
with 95% bootstrap intervals, the ratio of the policy's SR to the searcher's (the goal: >= 0.5;
the paper's 58.5 / 93.7 = 0.62), how often an action answer could not be parsed, and the
policy's env-steps/s. Beside each SR, what the policy did against the truth it never sees
(clcot_kit.training.behaviour): how often its target was in view and a stop would have won,
whether its first perception answer named the target, its action shares, its stops and its
blocked forward moves. Fine-tune the models first, e.g.

    python -m clcot_kit finetune --preset small --weighting uniform
"""

from __future__ import annotations

import argparse
import os
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from results_file import machine_stamp, publish  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.core.actions import ACTION_NAMES  # noqa: E402
from clcot_kit.core.config_training import ACTION_READOUTS  # noqa: E402
from clcot_kit.demos import prior_study as ps  # noqa: E402
from clcot_kit.training.behaviour import behaviour  # noqa: E402
from clcot_kit.training.closed_loop import evaluate_policy, policy_from_folder  # noqa: E402


def fmt(summary, key: str) -> str:
    m = summary.metrics[key]
    return f"{100 * m.mean:.1f} [{100 * m.low:.1f}, {100 * m.high:.1f}]"


def behaviour_rows(name: str, b: dict[str, float]) -> list[tuple[str, str]]:
    """The behaviour report in four rows (shares as fractions)."""
    shares = " / ".join(f"{b[f'action share: {a}']:.3f}" for a in ACTION_NAMES)
    return [
        (f"{name}: episodes with the target in view; with a winning stop at some step",
         f"{b['episodes with the target ever in view']:.2f}; "
         f"{b['episodes where a stop would have won at some step']:.2f}"),
        (f"{name}: action shares {' / '.join(ACTION_NAMES)}", shares),
        (f"{name}: P1 names the target, in view (recall); out of view (false alarm)",
         f"{b['P1 names the target: when in view (recall)']:.2f}; "
         f"{b['P1 names the target: when not in view (false alarm)']:.2f}"),
        (f"{name}: stop where it wins; stop elsewhere; forward moves blocked",
         f"{b['stop chosen where it would have won']:.2f}; "
         f"{b['stop chosen elsewhere (a wrong stop)']:.3f}; "
         f"{b['move_forward that did not move (blocked)']:.2f}"),
    ]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--per-scene", type=int, default=10, help="episodes per val scene")
    parser.add_argument("--batch", type=int, default=None, help="environments per batch")
    parser.add_argument("--no-record", action="store_true")
    parser.add_argument(
        "--readout",
        default=None,
        choices=ACTION_READOUTS,
        help="policy.action_readout (default the preset's, parse)",
    )
    parser.add_argument("--models", default="*-h*", help="a glob of model folders (default all)")
    parser.add_argument("--out", default=None, help="root of the run folder (default runs/)")
    args = parser.parse_args()
    preset = ck.get_preset("small")
    if args.readout:
        preset = replace(preset, policy=replace(preset.policy, action_readout=args.readout))
    out = ck.run_dir(preset, args.out)
    episodes = ps.first_per_scene(ps.study_episodes(preset, "val"), args.per_scene)
    searcher = ps.run_study(preset, episodes, ("searcher_layout",), workers=1)["searcher_layout"]
    base = ck.metrics.summarize(searcher, ("success", "spl"), seed=0)
    rows = [("episodes (val, novel scenes)", str(len(episodes))),
            ("human-like searcher SR / SPL",
             f"{fmt(base, 'success')} / {fmt(base, 'spl')}")]  # fmt: skip
    for folder in sorted((out / "models").glob(args.models)):
        if not (folder / "training.json").is_file():
            continue
        policy = policy_from_folder(preset, folder, out)
        result = evaluate_policy(preset, policy, episodes, batch_size=args.batch,
                                 keep_chains=len(episodes))  # fmt: skip
        s, counts = result["summary"], result["counts"]
        ratio = s.metrics["success"].mean / max(base.metrics["success"].mean, 1e-9)
        unparsed = counts.get("unparsed", 0) / max(1, counts.get("steps", 1))
        rows.append((f"{folder.name}: SR / SPL", f"{fmt(s, 'success')} / {fmt(s, 'spl')}"))
        rows.append((f"{folder.name}: SR / searcher SR", f"{ratio:.2f}"))
        rows.append((f"{folder.name}: unparsed actions; env-steps/s",
                     f"{unparsed:.3f}; {result['env_steps_per_second']:.0f}"))  # fmt: skip
        rows += behaviour_rows(folder.name, behaviour(preset, result["trajectories"],
                                                      result["chains"]))  # fmt: skip
    out = out.resolve()
    root = Path(__file__).resolve().parent.parent
    where = out.relative_to(root) if out.is_relative_to(root) else out
    stamp = machine_stamp(f"one thread, small preset, the models of {where}, action readout "
                          f"{preset.policy.action_readout}")  # fmt: skip
    publish("policy_closed_loop", "The fine-tuned policy in closed loop", stamp, rows,
            not args.no_record)  # fmt: skip


if __name__ == "__main__":
    main()
