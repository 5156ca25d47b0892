"""Procedural houses: rooms along a hallway, doors, walls, and furniture drawn from a room prior.

`generate_house(scene_id, seed, cfg)` builds one house in five steps; every number comes from the
data files (clcot_kit.core.layout, data/README.md) or from `HouseConfig`:

    +---------+----------+---------+
    | bedroom D bathroom | office  |     north row
    +----D----+----D-----+---D-----+
    |            hallway           |     the spine (room 0)
    +----D---+-----D-----+---D-----+
    | living D  dining   D kitchen |     south row       D = door
    +--------+-----------+---------+

1. **Room types.** `min_rooms..max_rooms` rooms, one of them the hallway. The other types are
   drawn by `p_in_house`, commonest first (a small house gets a kitchen, bedroom and bathroom
   before a gym), then extra rooms in proportion to it, at most `max_count` of a type.
   Coverage bias: house number N *features* the categories whose id is N mod 4 (`FEATURE_CYCLE`);
   room types that can hold them are chosen first and they are placed first, so any four
   consecutive houses (each preset's training split) hold all 21 categories, the 5 unseen too.
2. **Arrangement.** Rooms are chained into neighbours by `room_adjacency.csv` (living - dining -
   kitchen - laundry, bedroom - bathroom - bedroom) and the chain is cut into two rows along a
   straight hallway, balancing the rows but cutting weak pairs before strong ones (the kitchen
   stays by the dining room). Every room has a door to the hallway, so every room is reachable;
   neighbours in a row may share a door too.
3. **Walls.** Each room is framed by four strips of half the wall thickness, cut open at doors,
   so a wall between two rooms is `wall_thickness` thick and each face has its own room's
   colour; exterior walls are one strip thick. Room sizes and doors snap to `SNAP`.
4. **Furniture.** Each room draws categories from `room_object_prior.csv` (counts times
   `furniture_fill`) and places them, the room's defining categories first (a bathroom's toilet)
   and bulky before small: against a wall, in a corner or in the centre, as the category allows.
   A placement is rejected if it overlaps another object, blocks a door's approach, leaves a gap
   the agent only just squeezes through (`Embodiment.squeeze`), or breaks
   the room's floor, checked on a local `NavGrid`: one connected navigable region, every door
   reachable, every object approachable (within `goal_reach`: agent radius + success distance).
5. **Verification.** The whole house is checked with `NavGrid.from_scene` for the same body and
   grid: every room navigable, all navigable cells one component, every object approachable.
   Should that ever fail, the most recently placed objects are removed until it holds.

Steps 4 and 5 are made for an `Embodiment`: the preset's agent, grid and goal reach
(`load_scene`), the defaults otherwise. Same (scene_id, seed, cfg, embodiment) gives the same
`Scene.to_json()` bytes.

Where the steps live: `clcot_kit.sim.floorplan` (steps 1-3), `clcot_kit.sim.furnish` (step 4), this
module (the scene ids and seeds of a preset's splits, step 5 and the assembly). The config checks
are `clcot_kit.core.config.check_house_config`, so a preset fails early, before any house is made.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import asdict, replace
from functools import lru_cache

import numpy as np

from clcot_kit.core import layout
from clcot_kit.core.config import (
    DOOR_MARGIN,
    HALLWAY,
    HouseConfig,
    Preset,
    SplitConfig,
    check_house_config,
)
from clcot_kit.sim import appearance
from clcot_kit.sim.floorplan import SNAP, SPLIT_PENALTY, floor_plan
from clcot_kit.sim.furnish import WALL_GAP, Embodiment, approachable, furnish
from clcot_kit.sim.geodesic import NavGrid
from clcot_kit.sim.scene import Scene

__all__ = [  # the constants of the steps live in their modules; re-exported here
    "DOOR_MARGIN",
    "FEATURE_CYCLE",
    "HALLWAY",
    "SNAP",
    "SPLIT_PENALTY",
    "WALL_GAP",
    "Embodiment",
    "check_house_config",
    "featured_categories",
    "generate_house",
    "load_scene",
    "scene_ids",
    "scene_seed",
]

FEATURE_CYCLE = 4


# ---- scene ids and seeds ------------------------------------------------------------------------
def scene_ids(splits: SplitConfig) -> dict[str, list[str]]:
    """`train` (house_000 ...), `val` (the next ids) and nested `train_<k>` (the first k)."""
    n_train, n_val = splits.n_train_scenes, splits.n_val_scenes
    if n_train < 1 or n_val < 0:
        raise ValueError(
            f"splits.n_train_scenes must be >= 1 and n_val_scenes >= 0, got {n_train}, {n_val}"
        )
    for k in splits.subset_sizes:
        if not 1 <= k <= n_train:
            raise ValueError(f"splits.subset_sizes: {k} is not in 1..{n_train}")
    train = [f"house_{i:03d}" for i in range(n_train)]
    ids = {"train": train, "val": [f"house_{i:03d}" for i in range(n_train, n_train + n_val)]}
    ids.update({f"train_{k}": train[:k] for k in splits.subset_sizes})
    return ids


def scene_seed(scene_id: str, splits: SplitConfig) -> int:
    """The generator seed of a scene: stable across runs, machines and Python versions."""
    entropy = [int(splits.seed), zlib.crc32(scene_id.encode())]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def load_scene(scene_id: str, preset: Preset) -> Scene:
    """The preset's scene `scene_id`, generated deterministically (cached; do not mutate it)."""
    ids = scene_ids(preset.splits)
    valid = ids["train"] + ids["val"]
    if scene_id not in valid:
        raise ValueError(
            f"unknown scene {scene_id!r} for preset {preset.name!r}; valid ids: "
            f"{valid[0]} ... {valid[-1]} ({len(valid)} scenes)"
        )
    return _cached_scene(scene_id, preset.house, preset.splits, Embodiment.of(preset))


@lru_cache(maxsize=128)
def _cached_scene(scene_id: str, cfg: HouseConfig, splits: SplitConfig, body: Embodiment) -> Scene:
    """Keyed by everything the house depends on: the id, the house config, the seed's source and
    the body it is verified for (so a preset with a wider agent gets its own houses)."""
    return generate_house(scene_id, scene_seed(scene_id, splits), cfg, body)


def featured_categories(scene_id: str) -> tuple[str, ...]:
    """Categories house N must contain (ids = N mod FEATURE_CYCLE); none for other ids."""
    match = re.fullmatch(r"house_(\d+)", scene_id)
    if match is None:
        return ()
    n = int(match.group(1))
    return tuple(
        c for c, cat in layout.CATEGORIES.items() if cat.id % FEATURE_CYCLE == n % FEATURE_CYCLE
    )


# ---- generation ---------------------------------------------------------------------------------
def generate_house(
    scene_id: str, seed: int, cfg: HouseConfig, body: Embodiment | None = None
) -> Scene:
    """One house, furnished and verified for `body` (default: the default agent, grid and task;
    `Embodiment.of(preset)` for a preset's); the same arguments give the same `to_json()` bytes."""
    body = body or Embodiment()
    check_house_config(cfg, body.agent, body.nav)
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    featured = featured_categories(scene_id)
    rooms, doors, walls = floor_plan(rng, featured, cfg)
    objects, skipped = furnish(rng, rooms, doors, walls, featured, cfg, body)
    boxes = [replace(b, box_id=i) for i, b in enumerate(walls + objects)]
    width = max(b.x1 for b in walls)
    depth = max(b.y1 for b in walls)
    scene = Scene(scene_id, int(seed), width, depth, cfg.wall_height, rooms, doors, boxes)
    scene, removed = _verify(scene, body)
    scene = appearance.dress(scene)  # instance colours, patterns, lighting: a generator of its own
    scene.meta = {
        "generator": "clcot_kit.sim.house",
        "house_config": asdict(cfg),
        "featured": list(featured),
        "featured_skipped": skipped,
        "objects_removed_by_verification": removed,
        "counts": {
            "rooms": len(rooms),
            "doors": len(doors),
            "walls": len(walls),
            "objects": len(scene.objects),
        },
    }
    return scene


def _verify(scene: Scene, body: Embodiment) -> tuple[Scene, int]:
    """Check the whole house on the body's grid; drop objects until every check holds."""
    n_walls, removed = len(scene.boxes) - len(scene.objects), 0
    while True:
        grid = NavGrid.from_scene(scene, body.nav, body.agent)
        problems = grid.connectivity_problems(scene)
        objects = scene.boxes[n_walls:]
        far = [i for i, b in enumerate(objects) if not approachable(grid, b, body.reach)]
        if not problems and not far:
            return scene, removed
        if not objects:
            raise RuntimeError(f"{scene.scene_id}: the empty house fails its checks: {problems}")
        drop = set(far) if far and not problems else {len(objects) - 1}  # newest object first
        kept = [b for i, b in enumerate(objects) if i not in drop]
        scene.boxes = [replace(b, box_id=i) for i, b in enumerate(scene.boxes[:n_walls] + kept)]
        removed += len(drop)
