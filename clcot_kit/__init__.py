"""clcot-kit: CL-CoTNav rebuilt in miniature, end to end on a CPU.

    import clcot_kit as ck
    env = ck.ObjectNavEnv(preset="tiny", split="val")
    obs, info = env.reset(seed=0)

One subpackage per pipeline stage, data flowing one way (each imports only those above it):

    core    the shared bottom layer: actions, data/ readers, records, configs and presets, io
    sim     the floorplan simulator and the ObjectNav env          (notebooks 00, 01)
    demos   demonstrators, raw collection, cleaning, Table I        (notebook 02)
    hcot    H-CoT annotation, answerers, closed-loop confidence     (notebooks 03, 04)
    training  the compact VLM, stage 0 and LoRA stage 1, the policy (notebook 05; loads torch:
            `from clcot_kit.training import stages`)

`pipeline` runs the stages in order (`python -m clcot_kit reproduce`). The short names below are
the ones notebooks use most; everything else is reached through its subpackage
(`ck.demos.cleaning`, `ck.hcot.confidence`, ...).
"""

from __future__ import annotations

import gymnasium as gym

from clcot_kit import core, demos, hcot, pipeline, sim
from clcot_kit.core import layout
from clcot_kit.core.actions import ACTION_NAMES
from clcot_kit.core.config import Preset, get_preset
from clcot_kit.core.records import EpisodeRecord, Trajectory, load_episodes, save_episodes
from clcot_kit.core.runs import run_dir
from clcot_kit.demos import Demo, DemoSet, HumanLikeSearcher, ShortestPathOracle, load_demos
from clcot_kit.sim import (
    ObjectNavEnv,
    World,
    generate_house,
    get_world,
    load_scene,
    metrics,
    scene_ids,
)

ENV_ID = "clcot/ObjectNav-v0"
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="clcot_kit.sim.env:ObjectNavEnv")

__all__ = [
    "ACTION_NAMES",
    "Demo",
    "DemoSet",
    "ENV_ID",
    "EpisodeRecord",
    "HumanLikeSearcher",
    "ObjectNavEnv",
    "Preset",
    "ShortestPathOracle",
    "Trajectory",
    "World",
    "core",
    "demos",
    "generate_house",
    "get_preset",
    "get_world",
    "hcot",
    "layout",
    "load_demos",
    "load_episodes",
    "load_scene",
    "metrics",
    "pipeline",
    "run_dir",
    "save_episodes",
    "scene_ids",
    "sim",
]
