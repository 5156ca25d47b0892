"""The 2D floorplan simulator: procedural houses, physics, an RGB-D camera, and ObjectNav.

Notebooks 00 (the problem) and 01 (the simulator). Paper: §III-A (the task: actions, success,
500 steps) and §IV-B (the embodiment: 0.88 m tall, 0.18 m radius, 79° HFoV); §IV-C (SR, SPL,
SoftSPL).

Public names: `ObjectNavEnv` (gymnasium, `clcot/ObjectNav-v0`), `World` / `get_world` (one scene
ready to act in), `generate_house` / `load_scene` / `scene_ids`, `Scene`, `NavGrid` (occupancy and
geodesic distances), `Camera`, `metrics` (success, SPL, SoftSPL, bootstrap intervals),
`RandomAgent` / `run_episodes`, `viz` and `widgets` (maps, frames, the episode player, teleop),
`perception` / `perception_metrics` / `perception_report` (the perception gap: a colour lookup
against a small CNN, instance F1 per category; `perception_cnn` loads torch and is imported
on demand).

Data flow: a preset and a scene id -> `house` (floorplan, then furnish, then verification on the
agent's grid) -> a `Scene` -> `World` (grid, distance fields to each category's view points,
pymunk body, camera) -> `ObjectNavEnv` (observations, rewards, Habitat's measures) -> trajectories
and metrics. Nothing here knows about demonstrations or annotation.
"""

from __future__ import annotations

from clcot_kit.sim import (
    agents,
    camera,
    env,
    geodesic,
    house,
    metrics,
    perception,
    perception_metrics,
    perception_report,
    physics,
    raster,
    scene,
    viz,
    widgets,
    world,
)
from clcot_kit.sim.agents import RandomAgent, outcome_records, run_episodes
from clcot_kit.sim.camera import Camera
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.sim.geodesic import NavGrid
from clcot_kit.sim.house import generate_house, load_scene, scene_ids
from clcot_kit.sim.scene import Scene
from clcot_kit.sim.world import World, get_world, sample_episodes

__all__ = [
    "Camera",
    "NavGrid",
    "ObjectNavEnv",
    "RandomAgent",
    "Scene",
    "World",
    "agents",
    "camera",
    "env",
    "generate_house",
    "geodesic",
    "get_world",
    "house",
    "load_scene",
    "metrics",
    "outcome_records",
    "perception",
    "perception_metrics",
    "perception_report",
    "physics",
    "raster",
    "run_episodes",
    "sample_episodes",
    "scene",
    "scene_ids",
    "viz",
    "widgets",
    "world",
]
