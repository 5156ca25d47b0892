"""Procedural houses: rooms along a hallway, doors, walls, and furniture drawn from a room prior.

`generate_house(scene_id, seed, cfg)` builds one house in five steps; every number comes from the
data files (clcot_kit.layout, data/README.md) or from `HouseConfig`:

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
   colour; exterior walls are one strip thick. Room sizes and doors snap to 5 cm.
4. **Furniture.** Each room draws categories from `room_object_prior.csv` (counts times
   `furniture_fill`) and places them, the room's defining categories first (a bathroom's toilet)
   and bulky before small: against a wall, in a corner or in the centre, as the category allows.
   A placement is rejected if it overlaps another object, blocks a door's approach, leaves a gap
   the agent only just squeezes through (`SQUEEZE`), or breaks
   the room's floor, checked on a local `NavGrid`: one connected navigable region, every door
   reachable, every object approachable (within agent radius + success distance).
5. **Verification.** The whole house is checked with `NavGrid.from_scene` (default agent, 5 cm
   cells): every room navigable, all navigable cells one component, every object approachable.
   Should that ever fail, the most recently placed objects are removed until it holds.

Same (scene_id, seed, cfg) gives the same `Scene.to_json()` bytes.

Where the steps live: `clcot_kit.floorplan` (steps 1-3), `clcot_kit.furnish` (step 4), this
module (the scene ids and seeds of a preset's splits, config checks, step 5 and the assembly).
"""

from __future__ import annotations

import math
import re
import zlib
from dataclasses import asdict, fields, replace
from functools import lru_cache

import numpy as np

from clcot_kit import layout
from clcot_kit.config import HouseConfig, Preset, SplitConfig
from clcot_kit.floorplan import DOOR_MARGIN, HALLWAY, SNAP, SPLIT_PENALTY, floor_plan
from clcot_kit.furnish import (
    AGENT,
    CENTER_MARGIN,
    DOOR_APPROACH,
    NAV,
    REACH,
    SQUEEZE,
    WALL_GAP,
    approachable,
    furnish,
)
from clcot_kit.geodesic import NavGrid
from clcot_kit.scene import Scene

__all__ = [  # the constants of the steps live in their modules; re-exported here
    "CENTER_MARGIN",
    "DOOR_APPROACH",
    "DOOR_MARGIN",
    "FEATURE_CYCLE",
    "HALLWAY",
    "REACH",
    "SNAP",
    "SPLIT_PENALTY",
    "SQUEEZE",
    "WALL_GAP",
    "check_house_config",
    "featured_categories",
    "generate_house",
    "load_scene",
    "scene_ids",
    "scene_seed",
]

FEATURE_CYCLE = 4


# ---- config checks ------------------------------------------------------------------------------
def check_house_config(cfg: HouseConfig) -> HouseConfig:
    """ValueError naming the field when a HouseConfig value cannot make a valid house."""
    if HALLWAY not in layout.ROOM_TYPES:
        raise ValueError(f"{layout.DATA_DIR / 'rooms.csv'} must define the room type {HALLWAY!r}")
    others = [t for n, t in layout.ROOM_TYPES.items() if n != HALLWAY and t.p_in_house > 0]
    capacity = 1 + sum(t.max_count for t in others)
    squeeze = 2 * (AGENT.radius + NAV.cell_size * (1 + math.sqrt(0.5)))  # agent on the grid
    rules = [
        ("min_rooms", cfg.min_rooms >= 2, ">= 2 (the hallway and one room)"),
        ("max_rooms", cfg.max_rooms >= cfg.min_rooms, f">= house.min_rooms ({cfg.min_rooms})"),
        ("max_rooms", cfg.max_rooms <= capacity, f"<= {capacity} (sum of max_count in rooms.csv)"),
        ("door_width", cfg.door_width > squeeze, f"> {squeeze:.2f} m so the agent fits through"),
        (
            "min_room_size",
            cfg.min_room_size >= cfg.door_width + 2 * DOOR_MARGIN,
            f">= door_width + {2 * DOOR_MARGIN} m so a door fits in every wall",
        ),
        ("max_room_size", cfg.max_room_size >= cfg.min_room_size, ">= house.min_room_size"),
        ("hallway_width", cfg.hallway_width > squeeze, f"> {squeeze:.2f} m so the agent fits"),
        ("wall_thickness", cfg.wall_thickness > 0, "> 0"),
        ("wall_height", cfg.wall_height > AGENT.height, f"> the agent height {AGENT.height} m"),
        ("furniture_fill", cfg.furniture_fill >= 0, ">= 0"),
        ("max_placement_tries", cfg.max_placement_tries >= 1, ">= 1"),
    ]
    _check_finite(cfg)
    for name, ok, allowed in rules:
        if not ok:
            raise ValueError(f"house.{name} = {getattr(cfg, name)!r} is not allowed ({allowed})")
    return cfg


def _check_finite(cfg: HouseConfig) -> None:
    for name in (f.name for f in fields(cfg)):
        value = getattr(cfg, name)
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise ValueError(f"house.{name} = {value!r} must be a finite number")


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
    return _cached_scene(scene_id, preset.house, preset.splits)


@lru_cache(maxsize=128)
def _cached_scene(scene_id: str, cfg: HouseConfig, splits: SplitConfig) -> Scene:
    return generate_house(scene_id, scene_seed(scene_id, splits), cfg)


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
def generate_house(scene_id: str, seed: int, cfg: HouseConfig) -> Scene:
    """One house; the same arguments give the same `to_json()` bytes."""
    check_house_config(cfg)
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    featured = featured_categories(scene_id)
    rooms, doors, walls = floor_plan(rng, featured, cfg)
    objects, skipped = furnish(rng, rooms, doors, walls, featured, cfg)
    boxes = [replace(b, box_id=i) for i, b in enumerate(walls + objects)]
    width = max(b.x1 for b in walls)
    depth = max(b.y1 for b in walls)
    scene = Scene(scene_id, int(seed), width, depth, cfg.wall_height, rooms, doors, boxes)
    scene, removed = _verify(scene)
    scene.meta = {
        "generator": "clcot_kit.house",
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


def _verify(scene: Scene) -> tuple[Scene, int]:
    """Check the whole house on the agent's grid; drop objects until every check holds."""
    n_walls, removed = len(scene.boxes) - len(scene.objects), 0
    while True:
        grid = NavGrid.from_scene(scene, NAV, AGENT)
        problems = grid.connectivity_problems(scene)
        objects = scene.boxes[n_walls:]
        far = [i for i, b in enumerate(objects) if not approachable(grid, b)]
        if not problems and not far:
            return scene, removed
        if not objects:
            raise RuntimeError(f"{scene.scene_id}: the empty house fails its checks: {problems}")
        drop = set(far) if far and not problems else {len(objects) - 1}  # newest object first
        kept = [b for i, b in enumerate(objects) if i not in drop]
        scene.boxes = [replace(b, box_id=i) for i, b in enumerate(scene.boxes[:n_walls] + kept)]
        removed += len(drop)
