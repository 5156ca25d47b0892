"""clcot-kit: CL-CoTNav rebuilt in miniature, end to end on a CPU.

    import clcot_kit as ck
    env = ck.ObjectNavEnv(preset="tiny", split="val")
    obs, info = env.reset(seed=0)

Modules (one concept each): config (presets), layout (data/ files), scene (data model);
house, floorplan, furnish (procedural houses); geodesic, gridgeom (occupancy grid, distances,
paths); physics (pymunk agent); camera, camera_kernels (RGB-D renderer); world (a scene ready to
act in); episodes (records, trajectories); env (the gymnasium task); metrics (SR, SPL, SoftSPL);
agents (simple policies and rollouts); viz, raster (pictures); widgets (episode player, teleop);
steering, egomap, searcher, oracle (the demonstrators); demos, demo_files (demonstrations and
their files); collect (raw collection); cleaning (paper §IV-A, Table I); prompts (H-CoT templates,
parsers), detector (simulated VLM detector), knowledge, knowledge_embedding (room/object
association sources), planner (L2 suggestions), confidence (closed-loop score and loss weight),
annotate (the hidden H-CoT pass), qa (sample records and files), qa_datasets (the annotate
stage), qa_eval, qa_viz (measuring and picturing annotations), hf_backend (a local transformers
model as answerer; imported on demand, it loads torch); pipeline (the stages of
`python -m clcot_kit`).
"""

from __future__ import annotations

import gymnasium as gym

from clcot_kit import (
    annotate,
    cleaning,
    collect,
    confidence,
    demo_files,
    demos,
    detector,
    knowledge,
    layout,
    metrics,
    pipeline,
    planner,
    prompts,
    qa,
    qa_datasets,
    qa_eval,
    qa_viz,
)
from clcot_kit.config import Preset, get_preset
from clcot_kit.demo_files import DemoSet, load_demos
from clcot_kit.demos import Demo
from clcot_kit.env import ACTION_NAMES, ObjectNavEnv
from clcot_kit.episodes import EpisodeRecord, Trajectory, load_episodes, save_episodes
from clcot_kit.house import generate_house, load_scene, scene_ids
from clcot_kit.oracle import ShortestPathOracle
from clcot_kit.searcher import HumanLikeSearcher, SearcherConfig
from clcot_kit.world import World, get_world

ENV_ID = "clcot/ObjectNav-v0"
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="clcot_kit.env:ObjectNavEnv")

__all__ = [
    "ACTION_NAMES",
    "annotate",
    "confidence",
    "detector",
    "knowledge",
    "planner",
    "prompts",
    "qa",
    "qa_datasets",
    "qa_eval",
    "qa_viz",
    "Demo",
    "DemoSet",
    "HumanLikeSearcher",
    "SearcherConfig",
    "ShortestPathOracle",
    "cleaning",
    "collect",
    "demo_files",
    "demos",
    "load_demos",
    "pipeline",
    "ENV_ID",
    "EpisodeRecord",
    "ObjectNavEnv",
    "Preset",
    "Trajectory",
    "World",
    "generate_house",
    "get_preset",
    "get_world",
    "layout",
    "load_episodes",
    "load_scene",
    "metrics",
    "save_episodes",
    "scene_ids",
]
