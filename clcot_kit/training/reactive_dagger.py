"""DAgger on the reactive demonstrator (issue 12, §0): does on-policy data make imitation navigate?

Why: every classifier trained on the reactive demonstrator's own steps scores 0 SR in closed loop
on `small`, with ~99% of its forward moves blocked (RESULTS.md, "A demonstrator whose reason the
policy can see"), though offline it matches the demonstrator on 0.79 of held-out steps. The
demonstrator turns 0.6 m before a wall, so a learner that drifts closer sees frames and
histories no row taught it: the compounding error of behaviour cloning. DAgger (Ross, Gordon and
Bagnell, 2011) plays the learner, asks the demonstrator, shadowing it, what it would have done
at each state the learner reached, adds those rows to the table and trains again.

- `shadow_play`: the learner acts; at each step the demonstrator is shown the same observation,
  says its action (the label) and is then told what was taken (`ReactiveDemonstrator.took`), so
  its next decision reads the state the learner made.
- `dagger`: round 0 is behaviour cloning on the demonstrator's own episodes; each later round
  plays the last classifier on the same training episodes (the learner alone: DAgger's mixing
  weight beta is 0 after round 0, the variant its paper reports works best in practice), adds
  the rows, and trains a new classifier from scratch on all of them.
- `score_round`: a round's classifier on val episodes in lockstep (`play_learner`): SR and SPL,
  its action shares, and the share of its forward moves that were blocked (read from its poses);
  `plot_rounds` draws them against the round.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure
from tqdm.auto import tqdm

from clcot_kit.core.actions import MOVE_FORWARD, N_ACTIONS
from clcot_kit.core.config import Preset
from clcot_kit.core.records import EpisodeRecord, Trajectory
from clcot_kit.demos.reactive import ReactiveConfig, ReactiveDemonstrator
from clcot_kit.sim.agents import outcome_records, run_lockstep
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.sim.metrics import Summary, summarize
from clcot_kit.training.behaviour import moved
from clcot_kit.training.learnability import DEFAULT_SIZE, observed_frames
from clcot_kit.training.learnability_models import (
    Classifier,
    ClassifierPolicy,
    InputSet,
    OneThread,
    TrainConfig,
    fit,
)
from clcot_kit.training.reactive_study import play, teacher_table


@dataclass
class DaggerRound:
    """One round: the classifier trained on every row so far, and how its rows were collected."""

    model: Classifier
    rows: int
    """Table rows the classifier was trained on (all rounds so far)."""
    collector_sr: float
    """SR on the training episodes of the policy that collected this round's new rows (the
    demonstrator in round 0, the previous round's classifier after it)."""
    agreement: float
    """Share of the collector's steps where it took the demonstrator's action (1 in round 0)."""


@dataclass
class ShadowPlay:
    """What `shadow_play` returns, one entry per episode."""

    frames: list[np.ndarray]
    """(steps, C, S, S) uint8: the frame each action was chosen on (C = 4 with depth)."""
    taken: list[list[int]]
    """The learner's actions (the rows' history)."""
    said: list[list[int]]
    """The demonstrator's action at each of those steps (the rows' label)."""
    records: list[dict]
    """Outcome records of the learner's episodes."""


def shadow_play(
    preset: Preset, episodes: Sequence[EpisodeRecord], split: str, learner: ClassifierPolicy,
    config: ReactiveConfig | None = None, size: int = DEFAULT_SIZE, progress: bool = True,
) -> ShadowPlay:  # fmt: skip
    """The learner plays each episode under the task's step limit, the demonstrator shadowing
    (frames with depth when the learner reads it)."""
    depth = "depth" in getattr(learner, "reads", ())
    env = ObjectNavEnv(preset, split=split)
    teacher = ReactiveDemonstrator(config)
    out = ShadowPlay([], [], [], [])
    with OneThread():
        for episode in tqdm(episodes, desc=f"dagger {learner.name}", disable=not progress):
            obs, info = env.reset(options={"episode": episode})
            teacher.reset(episode, env)
            learner.reset(episode)
            seen, taken, said, done = [], [], [], False
            while not done:
                seen.append(observed_frames([obs], size, depth)[0])
                said.append(teacher.act(obs, info))
                taken.append(learner.act(obs, info))
                teacher.took(taken[-1])
                obs, _, terminated, truncated, info = env.step(taken[-1])
                done = terminated or truncated
            out.frames.append(np.stack(seen))
            out.taken.append(taken)
            out.said.append(said)
            out.records.extend(outcome_records([env.trajectory]))
    return out


def dagger(
    preset: Preset, episodes: Sequence[EpisodeRecord], inputs: InputSet, rounds: int,
    cfg: TrainConfig | None = None, config: ReactiveConfig | None = None,
    size: int = DEFAULT_SIZE, progress: bool = True, split: str = "train",
) -> list[DaggerRound]:  # fmt: skip
    """Round 0 (behaviour cloning) and `rounds` DAgger rounds on the `split`'s `episodes`
    (`cfg`: how each round's classifier is trained; the study's `TrainConfig()` by default)."""
    cfg = cfg or TrainConfig()
    frames, actions, records = play(preset, episodes, split, config, size, progress, inputs.depth)
    played = list(episodes)
    taken, said = list(actions), list(actions)
    collector_sr, agreement = _success(records), 1.0
    out: list[DaggerRound] = []
    for round_ in range(rounds + 1):
        table = teacher_table(played, frames, taken, said)
        model = fit(table, np.arange(len(table)), inputs, cfg)
        out.append(DaggerRound(model, len(table), collector_sr, agreement))
        if round_ == rounds:
            break
        learner = ClassifierPolicy(model, f"round {round_}")
        new = shadow_play(preset, episodes, split, learner, config, size, progress)
        played += list(episodes)
        frames, taken, said = frames + new.frames, taken + new.taken, said + new.said
        collector_sr = _success(new.records)
        agreement = float(np.mean(np.concatenate(new.taken) == np.concatenate(new.said)))
    return out


def play_learner(
    preset: Preset, model: Classifier, episodes: Sequence[EpisodeRecord], name: str,
    n_envs: int = 32,
) -> list[Trajectory]:  # fmt: skip
    """A classifier on the val `episodes`, in lockstep (`learnability_models.closed_loop`, but
    returning the trajectories)."""
    with OneThread():
        return run_lockstep(
            lambda: ObjectNavEnv(preset, split="val"), ClassifierPolicy(model, name), episodes,
            n_envs, progress=False, desc=name,
        )  # fmt: skip


@dataclass
class RoundScore:
    """One round's classifier in closed loop on val episodes."""

    summary: Summary
    """SR and SPL with 95% bootstrap intervals (`metrics.summarize`)."""
    action_shares: np.ndarray
    """(6,) share of each action over all steps."""
    blocked: float
    """Share of its forward moves that were blocked (`blocked_share`)."""
    stopped: float
    """Share of episodes a stop ended (the others reached the task's step limit)."""
    mean_steps: float


def score_round(
    preset: Preset, result: DaggerRound, episodes: Sequence[EpisodeRecord], name: str
) -> RoundScore:
    """Play a round's classifier on the val `episodes` and score it."""
    trajectories = play_learner(preset, result.model, episodes, name)
    actions = np.concatenate([np.asarray(t.actions, int) for t in trajectories])
    steps = np.array([len(t.actions) for t in trajectories])
    return RoundScore(
        summarize(outcome_records(trajectories), ("success", "spl"), seed=preset.seed),
        np.bincount(actions, minlength=N_ACTIONS) / len(actions),
        blocked_share(trajectories),
        float(np.mean(steps < preset.task.max_steps)),
        float(steps.mean()),
    )


def plot_rounds(scores: dict[str, list[RoundScore]], ceiling: float | None = None) -> Figure:
    """SR (with its interval) and the blocked share of forward moves against the round, one line
    per input set (`scores`: name -> its rounds' scores); `ceiling`: the demonstrator's SR."""
    fig = Figure(figsize=(9, 3.2))
    left, right = fig.subplots(1, 2)
    for name, rounds in scores.items():
        x = np.arange(len(rounds))
        sr = [r.summary.metrics["success"] for r in rounds]
        left.errorbar(x, [100 * m.mean for m in sr], capsize=3, label=name, marker="o",
                      yerr=[[100 * (m.mean - m.low) for m in sr],
                            [100 * (m.high - m.mean) for m in sr]])  # fmt: skip
        right.plot(x, [r.blocked for r in rounds], marker="o", label=name)
    if ceiling is not None:
        left.axhline(100 * ceiling, color="gray", ls="--", label="the demonstrator")
    left.set(title="SR on val (%)", xlabel="DAgger round (0: behaviour cloning)")
    right.set(title="forward moves that were blocked", xlabel="DAgger round", ylim=(0, 1.05))
    for ax in (left, right):
        ax.grid(alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
    left.legend(fontsize=8)
    fig.tight_layout()
    return fig


def blocked_share(trajectories: Sequence[Trajectory]) -> float:
    """Share of all move_forward actions that left the agent where it was (`behaviour.moved`,
    from the poses; `behaviour.behaviour` reports the same figure after its replay)."""
    blocked = forward = 0
    for t in trajectories:
        is_forward = np.asarray(t.actions, int) == MOVE_FORWARD
        blocked += int((~moved(t)[is_forward]).sum())
        forward += int(is_forward.sum())
    return blocked / forward if forward else float("nan")


def _success(records: list[dict]) -> float:
    return float(np.mean([r["success"] for r in records])) if records else float("nan")
