"""One scene made ready to act in: house, occupancy grid, physics, camera and goal distance fields.

Building these (the grid, one distance field per target category) costs far more than a step
(benchmarks/sim_throughput.py measures both), so a `World` is built once per scene and cached;
every episode in that scene reuses it.

How success distance relates to Habitat: Habitat measures `distance_to_goal` to *view points*,
navigable points around each goal instance, and counts success within 0.1 m of one. The paper
says "within 0.2 m of the target". Here the goal set (our view points) is every navigable grid cell
whose centre lies within `goal_reach` = `radius + success_distance` of an instance footprint, i.e.
where the agent's body edge is within `success_distance` of the object (the paper's 0.2 m by
default). `distance_to_goal` is the geodesic distance to
that set, so it is 0 where a stop may succeed, as in Habitat. Success itself is tested exactly
(not on the grid): body edge to footprint < `success_distance` (habitat-lab's strict test), and
the target visible in the frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from clcot_kit.core import layout
from clcot_kit.core.config import Preset, goal_reach
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.sim.camera import Camera
from clcot_kit.sim.geodesic import NavGrid
from clcot_kit.sim.house import load_scene
from clcot_kit.sim.physics import AgentPhysics
from clcot_kit.sim.scene import Box, Scene


@dataclass
class World:
    preset: Preset
    scene: Scene
    navgrid: NavGrid
    physics: AgentPhysics
    camera: Camera
    _fields: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def build(cls, scene_id: str, preset: Preset) -> World:
        scene = load_scene(scene_id, preset)
        return cls(
            preset=preset,
            scene=scene,
            navgrid=NavGrid.from_scene(scene, preset.nav, preset.agent),
            physics=AgentPhysics(scene, preset.agent),
            camera=Camera(scene, preset.camera),
        )

    # ---- goals ------------------------------------------------------------------------------
    def targets(self, category: str) -> list[Box]:
        layout.category_id(category)  # raises with the allowed names if unknown
        return self.scene.instances_of(category)

    def goal_field(self, category: str) -> np.ndarray:
        """Geodesic distance (m) from every cell to the category's goal view points, cached."""
        if category not in self._fields:
            reach = goal_reach(self.preset.agent, self.preset.task)
            mask = self.navgrid.goal_mask(self.scene, category, reach)
            self._fields[category] = self.navgrid.distance_field(mask)
        return self._fields[category]

    def distance_to_goal(self, category: str, x: float, y: float) -> float:
        return float(self.navgrid.distance_at(self.goal_field(category), x, y))

    def edge_distance(self, category: str, x: float, y: float) -> float:
        """Distance from the agent's body edge to the nearest instance footprint (m)."""
        radius = self.preset.agent.radius
        return min((b.distance_to(x, y) for b in self.targets(category)), default=math.inf) - radius

    def reachable_categories(self, allowed: tuple[str, ...] | None = None) -> list[str]:
        """Categories present in the scene (and in `allowed`) with at least one reachable goal."""
        cats = [c for c in self.scene.categories_present() if allowed is None or c in allowed]
        return [c for c in cats if np.isfinite(self.goal_field(c)).any()]

    # ---- episodes ---------------------------------------------------------------------------
    def sample_episode(
        self, category: str, rng: np.random.Generator, episode_id: str = "", tries: int = 200
    ) -> EpisodeRecord:
        """A start pose on the navigable floor whose geodesic distance to the goal is finite and
        within the task's [min_start_distance, max_start_distance]."""
        task = self.preset.task
        field_ = self.goal_field(category)
        for _ in range(tries):
            (x, y) = self.navgrid.sample_navigable(rng, 1)[0]
            d = float(self.navgrid.distance_at(field_, x, y))
            if task.min_start_distance <= d <= task.max_start_distance and self.physics.is_free(
                x, y
            ):
                return EpisodeRecord(
                    # the default id names the start, so episodes sampled by env.reset differ
                    episode_id=episode_id or f"{self.scene.scene_id}_{category}_{x:.2f}_{y:.2f}",
                    preset=self.preset.name,
                    scene_id=self.scene.scene_id,
                    object_category=category,
                    start_position=(round(float(x), 4), round(float(y), 4)),
                    start_heading=round(float(rng.uniform(-math.pi, math.pi)), 4),
                    geodesic_distance=round(d, 4),
                )
        raise ValueError(
            f"{self.scene.scene_id}: no start found for target {category!r} in {tries} tries "
            f"(start distance must be within "
            f"[{task.min_start_distance}, {task.max_start_distance}] m)"
        )


@lru_cache(maxsize=32)
def get_world(scene_id: str, preset: Preset) -> World:
    """The cached World of a scene (Preset is frozen, so it can key the cache)."""
    return World.build(scene_id, preset)


def sample_episodes(
    preset: Preset,
    scene_ids: list[str],
    per_scene: int,
    seed: int,
    categories: tuple[str, ...] | None = None,
    prefix: str = "",
) -> list[EpisodeRecord]:
    """`per_scene` episodes in each scene, targets drawn uniformly from the reachable categories
    (limited to `categories`). One generator per scene, seeded from (seed, scene id), so a scene's
    episodes do not change when other scenes are added or removed."""
    records = []
    for scene_id in scene_ids:
        world = get_world(scene_id, preset)
        rng = np.random.default_rng([seed, *scene_id.encode()])
        cats = world.reachable_categories(categories)
        for k in range(per_scene if cats else 0):
            category = cats[int(rng.integers(len(cats)))]
            eid = f"{prefix}{scene_id}_{k:04d}"
            records.append(world.sample_episode(category, rng, episode_id=eid))
    return records
