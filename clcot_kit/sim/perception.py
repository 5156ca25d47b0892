"""The perception gap (issue 11): how hard is it to name the objects in the kit's frames?

Two detectors are scored against the renderer's instance map (`Frame.instance`, box_id + 1 per
pixel), per category:

- a hand-written **colour lookup** (`colour_lookup`): undo the fog from depth, match every pixel
  to the category colours of `data/categories.csv` under each face shade (allowing a brightness
  gain for lighting), then let each connected region vote for the category whose colours and
  height profile (`z0..z1`, the pixel height known from depth and the camera's pitch) fit it best;
- a small CNN trained on the kit's own frames (`clcot_kit.sim.perception_cnn`).

Both give a per-pixel category map; `instances_from_semantic` turns it into instances (connected
regions of one category, split where depth jumps). `score_frames` matches them one-to-one to the
true instances of the same category (IoU >= `iou_threshold`); only true instances of at least
`min_instance_area` of the frame are required (smaller ones are neither hits nor misses, and a
prediction on one is not a false positive). It tallies per category hits, misses and false
positives (F1), and a confusion table true category -> the category of the best-overlapping
prediction (or `none`). Frames come from `sample_frames`: poses in the preset's houses, most of
them near an object and facing it, at the two pitches the agent mostly uses.

Where it is used: `benchmarks/perception_gap.py`, notebook 01 ("The perception gap") and the
calibration of the annotator's simulated detector (`perception_report.write_confusions`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy import ndimage
from tqdm.auto import tqdm

from clcot_kit.core import layout
from clcot_kit.core.config import Preset
from clcot_kit.sim.camera import CEILING_COLOR, CHECKER_SHADE, FACE_SHADE, Camera
from clcot_kit.sim.geodesic import NavGrid
from clcot_kit.sim.house import load_scene, scene_ids
from clcot_kit.sim.scene import OBJECT

PLANE_TOLERANCE = 0.02
"""Metres: a pixel this close to the floor or ceiling height is floor or ceiling to the lookup."""
FACE_PENALTY = 40.0
"""RGB distance added when a pixel's colour fits a face of the other orientation (side vs top)."""
NONE = "none"
"""The confusion table's column for a true instance no prediction overlaps (a miss)."""


@dataclass(frozen=True)
class CnnConfig:
    """The small segmentation CNN of `perception_cnn` (a three-level U-Net)."""

    width: int = 16
    """Channels at the net's top resolution (x2, x4 deeper): small enough for a few CPU minutes."""
    levels: int = 4
    """Resolutions of the U-Net (3 or more). 4 with the dilated bottleneck lets a pixel see
    about a whole frame, so a 2 m sofa and a 0.5 m chair of one look differ in what it sees."""
    downsample: int = 2
    """The net sees frames shrunk by this factor (area average) and its logits are upsampled
    back: a 64-pixel frame costs a quarter of a 128-pixel one, objects stay a few pixels wide."""
    steps: int = 3200
    """Optimiser steps; a fixed count (not a time budget) keeps training deterministic. 3,200
    take ~16 minutes on one CPU thread (3.3 steps/s with another job on the other core). Longer
    pays: mean held-out F1 0.46 after 800 steps, 0.62 after 3,200 (small, seed 0)."""
    batch: int = 8
    """Crops (or whole shrunk frames) per step: on 800 frames, 400 steps of 8 beat 200 of 16
    (mean F1 0.31 against 0.28 at lr 1e-2), at the same cost."""
    crop: int = 64
    """Training crop side in shrunk pixels; at least the shrunk frame means whole frames, so
    every object is seen whole with its context (a fully convolutional net)."""
    lr: float = 2e-2
    """AdamW peak learning rate of the one-cycle schedule (warm-up, then cosine decay). With
    this short budget higher is better: 200 steps, 3e-3 -> mean F1 0.21, 1e-2 -> 0.28; 400
    steps, 1e-2 -> 0.31, 2e-2 -> 0.35 (small, 800 train / 200 val frames, seed 0)."""
    warmup: float = 0.1
    """Share of `steps` spent warming the learning rate up (batch norm statistics settle)."""
    weight_decay: float = 1e-4
    """Light AdamW weight decay."""
    background_weight: float = 0.3
    """Loss weight of background pixels (objects are a fifth of a frame and what we score)."""
    class_balance: float = 0.5
    """Exponent of the inverse-frequency category weights (0: none, 1: full inverse): rare
    categories (toilet, bathtub, shower) must not be folded into common look-alikes."""
    region_vote: bool = True
    """At prediction, each depth-connected object region takes one category (its summed
    probabilities), as the lookup's height vote does; else a 5-pixel probability smoothing."""


@dataclass(frozen=True)
class PerceptionStudyConfig:
    """The perception-gap study: frames, the instance metric and the CNN's budget."""

    train_frames: int = 1600
    """Frames from the training houses (the CNN learns from them)."""
    val_frames: int = 480
    """Frames from the val houses: both detectors are scored on these only (held-out scenes)."""
    near_object_share: float = 0.85
    """Share of poses placed near an object and facing it; the rest are uniform over the floor,
    so views of bare walls and doorways are present too."""
    view_distance: tuple[float, float] = (0.6, 3.5)
    """Metres from the agent to the centre of the object it faces (most of a room)."""
    heading_jitter: float = 25.0
    """Degrees: the faced object is off-centre by up to this much, so it is often cut."""
    pitches: tuple[float, ...] = (0.0, -30.0)
    """Degrees: level and one look_down, the pitches the searcher and the demos use most."""
    min_instance_area: float = 0.002
    """A true instance must cover this fraction of the frame to be required (33 pixels at 128²,
    8 at 64²): twice the simulated detector's min_area, below which nobody names things."""
    min_predicted_share: float = 0.5
    """Predicted regions smaller than this share of `min_instance_area` are dropped (specks at
    face edges), for both detectors."""
    iou_threshold: float = 0.5
    """A predicted instance hits a true one of its category at this IoU (COCO's loosest)."""
    depth_edge: float = 0.12
    """A relative depth jump between neighbouring pixels above this splits instances."""
    max_colour_distance: float = 60.0
    """RGB distance (after undoing fog) beyond which the lookup calls a pixel background."""
    lighting_gain: tuple[float, float] = (0.75, 1.3)
    """Brightness gains the lookup allows per pixel (lighting that varies by house)."""
    seed: int = 0
    """Seed of frame sampling and CNN training."""
    cnn: CnnConfig = field(default_factory=CnnConfig)
    """The CNN's size and budget."""

    @classmethod
    def tiny(cls) -> PerceptionStudyConfig:
        """A budget for tests and notebooks (seconds on the tiny preset, not a measurement)."""
        return cls(
            train_frames=64,
            val_frames=32,
            cnn=CnnConfig(
                width=12, levels=3, downsample=1, steps=60, batch=8, crop=32, lr=1e-2
            ),  # tiny's 64-pixel frames are not shrunk
        )


@dataclass
class FrameSet:
    """Rendered frames with their truth. Arrays are (N, H, W) unless noted."""

    rgb: np.ndarray
    """(N, H, W, 3) uint8."""
    depth: np.ndarray
    """float32 metres."""
    height: np.ndarray
    """float32 metres above the floor of each pixel's surface (from depth and pitch)."""
    instance: np.ndarray
    """int32 box_id + 1 (0 = floor, wall, ceiling)."""
    semantic: np.ndarray
    """int16 true category id + 1 per pixel (0 = background)."""
    scene_ids: list[str]
    """(N,) scene of each frame."""
    instance_category: list[np.ndarray]
    """(N,) per frame: (boxes + 1,) category id + 1 of each instance id (0 for id 0 and walls)."""

    def __len__(self) -> int:
        return len(self.scene_ids)


# ---- frames -------------------------------------------------------------------------------------
def sample_frames(preset: Preset, split: str, n: int, cfg: PerceptionStudyConfig) -> FrameSet:
    """`n` frames from the preset's `split` houses (`train` or `val`), spread evenly over them."""
    ids = scene_ids(preset.splits)[split]
    if not ids:
        raise ValueError(f"preset {preset.name!r} has no {split!r} scenes")
    rng = np.random.default_rng([cfg.seed, 1 if split == "train" else 2])
    per_scene = np.diff(np.linspace(0, n, len(ids) + 1).round().astype(int))
    parts = []
    for scene_id, k in tqdm(list(zip(ids, per_scene, strict=True)), desc=f"frames ({split})"):
        if k > 0:
            parts.append(_scene_frames(scene_id, preset, int(k), cfg, rng))
    return _concat(parts)


def _scene_frames(scene_id, preset, k, cfg, rng) -> FrameSet:
    scene = load_scene(scene_id, preset)
    grid = NavGrid.from_scene(scene, preset.nav, preset.agent)
    camera = Camera(scene, preset.camera)
    lut = np.zeros(len(scene.boxes) + 1, np.int16)  # instance id -> category id + 1
    objects = [b for b in scene.boxes if b.kind == OBJECT]
    for b in objects:
        lut[b.box_id + 1] = b.category_id + 1
    cells = grid.sample_navigable(rng, 4096)  # (4096, 2) candidate positions
    poses = [_pose(cells, objects, cfg, rng) for _ in range(k)]
    frames = [camera.render(*pose) for pose in poses]
    return FrameSet(
        rgb=np.stack([f.rgb for f in frames]),
        depth=np.stack([f.depth for f in frames]),
        height=np.stack(
            [pixel_height(f.depth, p[3], preset) for f, p in zip(frames, poses, strict=True)]
        ),
        instance=np.stack([f.instance for f in frames]),
        semantic=np.stack([lut[f.instance] for f in frames]),
        scene_ids=[scene_id] * k,
        instance_category=[lut] * k,
    )


def _pose(cells, objects, cfg, rng):
    """(x, y, heading, pitch) near an object and facing it, or uniform."""
    pitch = math.radians(cfg.pitches[int(rng.integers(len(cfg.pitches)))])
    if objects and rng.random() < cfg.near_object_share:
        box = objects[int(rng.integers(len(objects)))]
        centre = np.array([(box.x0 + box.x1) / 2, (box.y0 + box.y1) / 2])
        dist = np.hypot(*(cells - centre).T)
        near = np.flatnonzero((dist >= cfg.view_distance[0]) & (dist <= cfg.view_distance[1]))
        if near.size:
            x, y = cells[near[int(rng.integers(near.size))]]
            heading = math.atan2(centre[1] - y, centre[0] - x)
            heading += math.radians(cfg.heading_jitter) * rng.uniform(-1, 1)
            return float(x), float(y), heading, pitch
    x, y = cells[int(rng.integers(len(cells)))]
    return float(x), float(y), rng.uniform(-math.pi, math.pi), pitch


def pixel_height(depth: np.ndarray, pitch: float, preset: Preset) -> np.ndarray:
    """(H, W) height above the floor of each pixel's surface: the camera ray (1, v_r) in the
    camera's vertical plane, rotated by the pitch, scaled by the optical-axis depth."""
    h, w = depth.shape
    fy = 0.5 * w / math.tan(0.5 * math.radians(preset.camera.hfov))
    v = (0.5 * h - np.arange(h) - 0.5) / fy  # (H,)
    up = math.sin(pitch) + v * math.cos(pitch)  # (H,)
    return (preset.camera.camera_height + depth * up[:, None]).astype(np.float32)


def _concat(parts: list[FrameSet]) -> FrameSet:
    return FrameSet(
        *(np.concatenate([getattr(p, a) for p in parts]) for a in _ARRAYS),
        scene_ids=[s for p in parts for s in p.scene_ids],
        instance_category=[c for p in parts for c in p.instance_category],
    )


_ARRAYS = ("rgb", "depth", "height", "instance", "semantic")


# ---- from a category map to instances -----------------------------------------------------------
def instances_from_semantic(
    semantic: np.ndarray, depth: np.ndarray, cfg: PerceptionStudyConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Instances of a per-pixel category map ((H, W), category id + 1, 0 background): connected
    regions (4-neighbours) of one category, cut where depth jumps by more than `depth_edge`
    (relative), cut pixels given back to their neighbour region, regions smaller than
    `min_predicted_share * min_instance_area` of the frame dropped. Returns the (H, W) int32
    instance map (1..K) and the (K + 1,) category id + 1 of each instance (index 0 unused)."""
    edge = depth_edges(depth, cfg.depth_edge)
    smallest = cfg.min_predicted_share * cfg.min_instance_area * semantic.size  # pixels
    out = np.zeros(semantic.shape, np.int32)
    cats = [0]
    for c in np.unique(semantic[semantic > 0]).tolist():
        mask = semantic == c
        labels, k = ndimage.label(mask & ~edge)
        grown = ndimage.grey_dilation(labels, size=3)  # edge pixels join a neighbouring region
        labels = np.where(mask & (labels == 0), grown, labels)
        sizes = np.bincount(labels.ravel(), minlength=k + 1)
        keep = np.flatnonzero(sizes[1:] >= smallest) + 1  # region labels big enough
        renumber = np.zeros(k + 1, np.int32)
        renumber[keep] = np.arange(len(cats), len(cats) + keep.size)
        out = np.where(renumber[labels] > 0, renumber[labels], out)
        cats += [c] * keep.size
    return out, np.array(cats, np.int32)


def depth_edges(depth: np.ndarray, relative: float) -> np.ndarray:
    """(H, W) bool: the farther pixel of each neighbour pair whose depths differ by > relative."""
    edge = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        a, b = np.moveaxis(depth, axis, 0)[:-1], np.moveaxis(depth, axis, 0)[1:]
        jump = np.abs(a - b) > relative * np.minimum(a, b)
        view = np.moveaxis(edge, axis, 0)
        view[:-1] |= jump & (a > b)
        view[1:] |= jump & (b > a)
    return edge


# ---- the colour lookup --------------------------------------------------------------------------
@lru_cache(maxsize=1)
def _palettes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Category palettes (C, 4, 3): side x/y shades, top, bottom; background colours (B, 3);
    height profiles (C, 2) z0, z1. Cached: read once per process, like layout.CATEGORIES."""
    cats = list(layout.CATEGORIES.values())
    shade = np.array(FACE_SHADE)
    pal = np.array(
        [
            [*(np.array(c.color) * shade[:2, None]), *(np.array(c.top_color) * shade[2:, None])]
            for c in cats
        ]
    )
    rooms = layout.load_room_types().values()
    background = [CEILING_COLOR]
    for r in rooms:
        background += [r.floor_color, tuple(CHECKER_SHADE * np.array(r.floor_color))]
        background += [tuple(s * np.array(r.wall_color)) for s in FACE_SHADE[:2]]
    return (
        pal.astype(np.float32),
        np.array(background, np.float32),
        np.array([(c.z0, c.z1) for c in cats]),
    )


def colour_lookup(
    rgb: np.ndarray,
    depth: np.ndarray,
    height: np.ndarray,
    preset: Preset,
    cfg: PerceptionStudyConfig,
) -> np.ndarray:
    """(H, W) category id + 1 per pixel (0 background) from one frame's RGB, depth and pixel
    heights, using only the colours and heights in `data/` (no instance map)."""
    pal, background, heights = _palettes()
    colour = rgb.astype(np.float32) * (1.0 + preset.camera.fog * depth)[..., None]  # (H, W, 3)
    flat = colour.reshape(-1, 3)
    d_cat = _gain_distance(flat, pal.reshape(-1, 3), cfg.lighting_gain)  # (P, C*4)
    d_cat = d_cat.reshape(len(flat), *pal.shape[:2])  # (P, C, 4)
    # a top or bottom keeps its height from row to row, a side does not: the colours of the
    # other kind of face cost FACE_PENALTY more (not forbidden: a face's edge rows are unsure)
    is_flat = horizontal_faces(height, depth, preset).ravel()[:, None]  # (P, 1)
    side, top = d_cat[..., :2].min(2), d_cat[..., 2:].min(2)  # (P, C) each
    d_cat = np.minimum(side + FACE_PENALTY * is_flat, top + FACE_PENALTY * ~is_flat)  # (P, C)
    d_bg = _gain_distance(flat, background, cfg.lighting_gain).min(axis=1)  # (P,)
    best = d_cat.argmin(axis=1)
    is_object = (d_cat.min(axis=1) < d_bg) & (d_cat.min(axis=1) < cfg.max_colour_distance)
    # geometry: the floor (z ~ 0), the ceiling, and pixels at the depth limit (fog unknown) are
    # never objects
    wall_top = preset.house.wall_height - PLANE_TOLERANCE
    plane = (height < PLANE_TOLERANCE) | (height > wall_top)
    is_object &= ~(plane | (depth >= preset.camera.max_depth - 1e-3)).ravel()
    semantic = np.where(is_object, best + 1, 0).reshape(depth.shape).astype(np.int16)
    return _height_vote(semantic, d_cat.reshape(*depth.shape, -1), height, depth, heights, cfg)


def horizontal_faces(height: np.ndarray, depth: np.ndarray, preset: Preset) -> np.ndarray:
    """(H, W) bool: pixels whose surface height changes from row to row by less than a third
    of what a vertical face at their depth would show, to the row above or below (so: tops,
    bottoms, floor, ceiling)."""
    fy = 0.5 * depth.shape[1] / math.tan(0.5 * math.radians(preset.camera.hfov))
    diff = np.abs(np.diff(height, axis=0))  # (H - 1, W) metres per row
    pad = np.full((1, height.shape[1]), np.inf, np.float32)
    # the smaller step to the row above or below: a face a few rows tall is still seen as one
    step = np.minimum(np.vstack([pad, diff]), np.vstack([diff, pad]))  # (H, W)
    return step < depth / (3.0 * fy)


def _gain_distance(p: np.ndarray, c: np.ndarray, gain: tuple[float, float]) -> np.ndarray:
    """(P, K) distance of each pixel colour to each palette colour at its best brightness gain."""
    dot = p @ c.T  # (P, K)
    s = np.clip(dot / np.maximum((c * c).sum(1), 1.0), *gain)
    sq = (p * p).sum(1)[:, None] - 2 * s * dot + s * s * (c * c).sum(1)[None, :]
    return np.sqrt(np.maximum(sq, 0.0))


def _height_vote(semantic, d_cat, height, depth, heights, cfg) -> np.ndarray:
    """Each region of the per-pixel map takes the category whose colours and height profile fit
    its pixels best: colour distance plus a penalty for pixels outside the category's z0..z1."""
    instances, _ = instances_from_semantic(semantic, depth, cfg)
    k = int(instances.max())
    if k == 0:
        return np.zeros_like(semantic)
    z = height[..., None]  # (H, W, 1)
    outside = np.maximum(heights[:, 0] - 0.05 - z, 0) + np.maximum(z - heights[:, 1] - 0.05, 0)
    cost = (d_cat + 200.0 * outside).reshape(-1, d_cat.shape[-1])  # (P, C): 10 cm ~ 20 RGB steps
    index = instances.ravel()
    total = np.stack([np.bincount(index, cost[:, c], k + 1) for c in range(cost.shape[1])], 1)
    choice = total.argmin(axis=1) + 1  # (K + 1,) category id + 1 of each region
    return np.where(instances > 0, choice[instances], 0).astype(np.int16)
