"""Simple policies and the loop that runs any policy over a list of episodes.

A policy here is anything with `act(obs, info) -> int` and `reset(episode)`. Later stages add the
demonstrators and the fine-tuned VLM behind the same two methods, so `run_episodes` evaluates them
all the same way.

A model that acts for many environments in one call (a classifier, the VLM's batched chain)
runs through `run_lockstep` instead, behind a slot interface: `start(n)` before the first
episode, `reset_slot(slot, index)` when slot `slot` starts episode `index`, and
`act_slots(observations, slots) -> actions` for the slots still playing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from clcot_kit.core.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from clcot_kit.core.records import EpisodeRecord, Trajectory
from clcot_kit.sim.env import ObjectNavEnv


@dataclass
class RandomAgent:
    """Moves at random and stops at random: the floor every learned agent must beat."""

    seed: int = 0
    """Seed of the agent's own generator (reset per episode from the seed and the episode id)."""
    stop_probability: float = 0.01
    """Chance of calling stop at each step. Habitat's random baseline picks stop 1 time in 6, which
    ends episodes after ~6 steps; 1% lets it wander ~100 steps first, a fairer floor."""
    forward_probability: float = 0.6
    """Chance of move_forward; the rest is split between turn_left and turn_right."""
    name: str = "random"

    def reset(self, episode: EpisodeRecord) -> None:
        # Seed from the episode id too, so each episode's actions do not depend on run order.
        key = [self.seed, *episode.episode_id.encode()]
        self.rng = np.random.default_rng(key)

    def act(self, obs: dict, info: dict) -> int:
        u = self.rng.random()
        if u < self.stop_probability:
            return STOP
        if u < self.stop_probability + self.forward_probability:
            return MOVE_FORWARD
        return TURN_LEFT if self.rng.random() < 0.5 else TURN_RIGHT


def run_episode(env: ObjectNavEnv, agent, episode: EpisodeRecord) -> Trajectory:
    """Run one episode to the end; return the trajectory (actions, poses, outcome)."""
    obs, info = env.reset(options={"episode": episode})
    agent.reset(episode)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        done = terminated or truncated
    trajectory = env.unwrapped.trajectory
    trajectory.agent = getattr(agent, "name", type(agent).__name__)
    return trajectory


def run_episodes(
    env: ObjectNavEnv, agent, episodes: Iterable[EpisodeRecord], progress: bool = True
) -> list[Trajectory]:
    """Run the agent over episodes (with a progress bar); outcomes are in `t.outcome`."""
    episodes = list(episodes)
    bar = tqdm(episodes, desc=getattr(agent, "name", "agent"), disable=not progress)
    return [run_episode(env, agent, ep) for ep in bar]


def outcome_records(trajectories: Iterable[Trajectory]) -> list[dict]:
    """Per-episode metric dicts, the input of `metrics.summarize`."""
    return [dict(t.outcome, object_category=t.episode.object_category) for t in trajectories]


def run_lockstep(
    make_env: Callable[[], ObjectNavEnv], policy, episodes: Sequence[EpisodeRecord], n_envs: int,
    progress: bool = True, desc: str = "policy", ended: Callable[[int], None] | None = None,
) -> list[Trajectory]:  # fmt: skip
    """Play `episodes` with up to `n_envs` environments (`make_env()` makes one) stepped in
    lockstep: one `policy.act_slots` call per step for every slot still playing (see the module
    docstring). A slot whose episode ended takes the next one at once. Trajectories in episode
    order; each episode's actions are those one env at a time would give, as long as the policy
    acts on each slot alone (a batched model call can differ by float rounding). `ended(index)`
    is called as each episode ends (a worker process reporting its progress)."""
    episodes = list(episodes)
    envs = [make_env() for _ in range(min(n_envs, len(episodes)))]
    policy.start(len(envs))
    queue = iter(enumerate(episodes))
    trajectories: list[Trajectory | None] = [None] * len(episodes)
    playing: dict[int, tuple[int, dict]] = {}  # slot -> (episode index, its observation)

    def next_episode(slot: int) -> None:
        index, episode = next(queue, (None, None))
        if episode is not None:
            obs, _ = envs[slot].reset(options={"episode": episode})
            policy.reset_slot(slot, index)
            playing[slot] = (index, obs)

    for slot in range(len(envs)):
        next_episode(slot)
    with tqdm(total=len(episodes), desc=desc, disable=not progress) as bar:
        while playing:
            slots = sorted(playing)
            chosen = policy.act_slots([playing[s][1] for s in slots], slots)
            for slot, action in zip(slots, chosen, strict=True):
                obs, _, terminated, truncated, _ = envs[slot].step(action)
                if terminated or truncated:
                    index = playing.pop(slot)[0]
                    trajectories[index] = envs[slot].unwrapped.trajectory
                    bar.update(1)
                    if ended is not None:
                        ended(index)
                    next_episode(slot)
                else:
                    playing[slot] = (playing[slot][0], obs)
    return trajectories
