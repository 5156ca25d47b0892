"""How a house looks beyond its geometry: per-instance colours, patterns and lighting.

A flat colour per category makes a colour lookup a perfect detector. Real frames are harder:
two chairs are not the same red, a kitchen at night is not the kitchen at noon, and a cabinet
and a chest of drawers are made of the same wood. This module gives the renderer those
difficulties, all drawn from the scene seed and all stored in the scene, so a house file says
exactly how it looks:

- **look-alikes** come from `data/categories.csv`: categories of one `look` share their colours,
  and differ in shape, size, pattern and the rooms they stand in;
- **per-instance colours** (`dress`): each object's side and top colours are its category's
  times a brightness factor and a per-channel tint, both drawn around 1 with the category's
  `vary` as the spread;
- **per-house lighting** (`dress`, `Scene.lighting`): a light colour, an intensity, the direction
  of the main light (which sides are brighter) and a brightness per room;
- **patterns** (`Box.pattern`, drawn by the camera kernels): seams, slats, stripes, weave,
  tiles, blotches, frames, as `data/README.md` lists; and a surface-anchored grain on every
  surface (`CameraConfig.grain`).

`dress` draws from its own generator, seeded from the scene seed and `STREAM`, so the furniture
layout (drawn before, from the house generator's own generator) does not shift when looks change.
The camera turns a dressed scene into its tables with `lit_tables`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from clcot_kit.core import layout
from clcot_kit.core.layout_categories import MAX_VARY
from clcot_kit.sim.scene import OBJECT, Lighting, Scene

STREAM = 0xA99EA7
"""Second word of the appearance generator's seed (the first is the scene seed): a stream of
its own, so appearance draws never shift the house generator's."""

TINT_SHARE = 0.35
"""An instance's per-channel tint spreads this share of its brightness spread: instances of a
category differ mostly in lightness (a darker wood), a little in hue."""
MAX_INSTANCE_FACTOR = (1 + 2 * MAX_VARY) * (1 + 2 * TINT_SHARE * MAX_VARY)
"""Largest factor between an instance's colour channel and its category's (at vary = MAX_VARY)."""

FACE_SHADE_LOW = 0.78
"""Shade of a side turned 90 degrees from the main light (and of y-facing sides at azimuth 0)."""
TOP_SHADE, BOTTOM_SHADE = 0.92, 0.62
"""Shades of tops and bottoms: light comes from above, so they do not depend on the azimuth."""


@dataclass(frozen=True)
class AppearanceConfig:
    """How much houses and instances vary (clcot_kit.sim.appearance.dress)."""

    vary_scale: float = 1.0
    """Multiplies every category's `vary`; 0 gives every instance its category's colours."""
    intensity: tuple[float, float] = (0.7, 1.1)
    """Range of a house's light intensity: from a dim evening to a bright day."""
    warmth: float = 0.1
    """Largest shift of the light colour: red x (1 + w), blue x (1 - w), w in [-warmth, warmth],
    so the light ranges from cool daylight to warm bulbs."""
    room_gain: tuple[float, float] = (0.8, 1.1)
    """Range of each room's brightness factor (a lamp on or off)."""


def dress(scene: Scene, cfg: AppearanceConfig | None = None) -> Scene:
    """The scene with per-instance colours, patterns from its categories, and a lighting, all
    drawn from `scene.seed` (same scene -> same bytes). Objects of an unknown category keep
    their colours."""
    cfg = cfg or AppearanceConfig()
    if cfg.vary_scale < 0 or cfg.warmth < 0 or not 0 <= cfg.intensity[0] <= cfg.intensity[1]:
        raise ValueError(f"AppearanceConfig needs vary_scale, warmth >= 0 and 0 <= intensity[0] <= "
                         f"intensity[1], got {cfg}")  # fmt: skip
    rng = np.random.default_rng([int(scene.seed), STREAM])
    lighting = _draw_lighting(rng, len(scene.rooms), cfg)
    boxes = [_dress_box(rng, box, cfg) if box.kind == OBJECT else box for box in scene.boxes]
    return replace(scene, boxes=boxes, lighting=lighting)


def _draw_lighting(rng: np.random.Generator, n_rooms: int, cfg: AppearanceConfig) -> Lighting:
    warm = float(rng.uniform(-cfg.warmth, cfg.warmth))
    tint = (round(1.0 + warm, 4), 1.0, round(1.0 - warm, 4))
    intensity = round(float(rng.uniform(*cfg.intensity)), 4)
    azimuth = round(float(rng.uniform(0.0, 0.5 * math.pi)), 4)
    gains = tuple(round(float(g), 4) for g in rng.uniform(*cfg.room_gain, size=n_rooms))
    return Lighting(tint, intensity, azimuth, gains)


def _dress_box(rng: np.random.Generator, box, cfg: AppearanceConfig):
    """One object's instance colours (3 draws each, always, so one category's edit does not
    shift the next object's draws) and its category's pattern."""
    brightness = rng.normal(0.0, 1.0)
    channels = rng.normal(0.0, 1.0, size=3)
    if box.category not in layout.CATEGORIES:
        return box
    cat = layout.CATEGORIES[box.category]
    spread = cat.vary * cfg.vary_scale
    # clipped at 2 sigma: with a spread of 0.12 each channel stays within about +-35 % of the
    # category's (brightness +-24 %, times a tint of +-8 % per channel)
    factor = (1.0 + spread * np.clip(brightness, -2, 2)) * (
        1.0 + TINT_SHARE * spread * np.clip(channels, -2, 2)
    )  # (3,)
    return replace(
        box,
        color=_scaled(cat.color, factor),
        top_color=_scaled(cat.top_color, factor),
        pattern=cat.pattern,
        pattern_size=cat.pattern_size,
    )


def _scaled(rgb: tuple[int, int, int], factor: np.ndarray) -> tuple[int, int, int]:
    out = np.clip(np.rint(np.asarray(rgb, float) * factor), 0, 255).astype(int)
    return (int(out[0]), int(out[1]), int(out[2]))


# ---- what the camera reads -------------------------------------------------------------------
def face_shades(lighting: Lighting) -> np.ndarray:
    """(4,) brightness of x-facing sides, y-facing sides, tops and bottoms under `lighting`.

    A side facing the main light gets 1, one turned away FACE_SHADE_LOW; at azimuth 0 these are
    the neutral shades (1.0, 0.78, 0.92, 0.62)."""
    c, s = abs(math.cos(lighting.key_azimuth)), abs(math.sin(lighting.key_azimuth))
    low = FACE_SHADE_LOW
    return np.array([low + (1 - low) * c, low + (1 - low) * s, TOP_SHADE, BOTTOM_SHADE])


def light_factors(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(R + 1, 3) light per room (the last row: outside every room) and (N, 3) per box.

    A box is lit by the light of its room (walls: 1, their colour is looked up per room)."""
    light = scene.lighting
    base = np.asarray(light.tint, float) * light.intensity  # (3,)
    gains = np.asarray(light.room_gain or [1.0] * len(scene.rooms), float)
    room = np.vstack([gains[:, None] * base, base[None, :]])  # (R + 1, 3)
    box_room = np.array([b.room_id if b.kind == OBJECT else -1 for b in scene.boxes], int)
    boxes = np.where((box_room >= 0)[:, None], room[np.maximum(box_room, 0)], base)  # (N, 3)
    return room, boxes.reshape(len(scene.boxes), 3)


def pattern_code(name: str, where: str = "") -> int:
    """Index of a pattern name in layout.PATTERNS (the kernels' code); ValueError otherwise."""
    if name not in layout.PATTERNS:
        raise ValueError(
            f"{where}unknown pattern {name!r}; allowed values: {', '.join(layout.PATTERNS)}"
        )
    return layout.PATTERNS.index(name)
