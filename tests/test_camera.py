"""The RGB-D camera on hand-made rooms whose pictures can be worked out on paper."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from clcot_kit.core.config import CameraConfig
from clcot_kit.sim.camera import (
    CEILING_COLOR,
    FACE_SHADE,
    FACE_TOP,
    Camera,
    Frame,
    visible_fraction,
)
from clcot_kit.sim.scene import Box, Room, Scene

WALL_RGB = (200, 60, 60)
FLOOR_RGB = (40, 80, 200)
CAM_H = 0.88


def make_scene(objects=(), size=(4.0, 4.0), inner_walls=(), rooms=None) -> Scene:
    """A walled rectangle [0, w] x [0, d] (walls 0.1 m thick, 2.5 m high) plus given boxes.

    `objects` are (x0, y0, x1, y1, z0, z1, color, top_color); `inner_walls` are footprints.
    """
    w, d, t = size[0], size[1], 0.1
    footprints = [(-t, -t, w + t, 0), (-t, d, w + t, d + t), (-t, 0, 0, d), (w, 0, w + t, d)]
    footprints += list(inner_walls)
    boxes = [
        Box(i, "wall", *f, 0.0, 2.5, (128, 128, 128), (128, 128, 128))
        for i, f in enumerate(footprints)
    ]
    for x0, y0, x1, y1, z0, z1, color, top in objects:
        boxes.append(
            Box(len(boxes), "object", x0, y0, x1, y1, z0, z1, color, top, "table", 1, 0, "center")
        )
    if rooms is None:
        rooms = [Room(0, "living_room", 0.0, 0.0, w, d, FLOOR_RGB, WALL_RGB)]
    return Scene("test_room", 0, w, d, 2.5, rooms, [], boxes)


def camera(scene: Scene, h: int = 65, w: int = 65, fog: float = 0.0, grain: float = 0.0) -> Camera:
    """Without fog and grain by default, so colours can be worked out on paper."""
    cfg = CameraConfig(height=h, width=w, fog=fog, camera_height=CAM_H, grain=grain)
    return Camera(scene, cfg)


def row_slopes(cam: Camera) -> np.ndarray:
    """(H,) slope (up / forward) of each row's ray at zero pitch."""
    h = cam.cfg.height
    return (0.5 * h - np.arange(h) - 0.5) / cam.fy


def col_offsets(cam: Camera) -> np.ndarray:
    """(W,) rightward offset / forward of each column's ray."""
    w = cam.cfg.width
    return (np.arange(w) + 0.5 - 0.5 * w) / cam.fx


# ---- depth ----------------------------------------------------------------------------------
def test_wall_straight_ahead_depth_is_its_distance():
    cam = camera(make_scene())
    frame = cam.render(1.0, 2.0, 0.0, 0.0)  # facing the wall at x = 4, 3 m away
    assert abs(frame.depth[32, 32] - 3.0) < 0.01
    # camera-axis depth: every pixel of a fronto-parallel wall has the same depth
    on_far_wall = np.abs(col_offsets(cam)) * 3.0 < 1.9
    assert np.allclose(frame.depth[32, on_far_wall], 3.0, atol=1e-4)


def test_depth_is_clipped_to_the_configured_range():
    near = camera(make_scene()).render(3.7, 2.0, 0.0, 0.0)  # 0.3 m from the wall
    assert np.allclose(near.depth[32, 20:45], 0.5)
    far = camera(make_scene(size=(12.0, 4.0))).render(0.5, 2.0, 0.0, 0.0)  # 11.5 m
    assert far.depth[32, 32] == pytest.approx(5.0)
    assert far.depth.min() >= 0.5 and far.depth.max() <= 5.0


def test_zero_pitch_column_matches_an_exact_ray_cast():
    """The centre column against a hand-computed nearest hit: floor, ceiling, box or wall."""
    box = (2.0, 1.5, 2.4, 2.5, 0.0, 0.5, (120, 60, 20), (250, 240, 10))  # low box, 1 m ahead
    cam = camera(make_scene([box]), h=129, w=65)
    frame = cam.render(1.0, 2.0, 0.0, 0.0)
    expected = []
    for s in row_slopes(cam):
        hits = [(2.5 - CAM_H) / s if s > 0 else -CAM_H / s if s < 0 else np.inf, 3.0]
        if -CAM_H <= s * 1.0 <= 0.5 - CAM_H:  # front face at forward 1.0
            hits.append(1.0)
        if s < 0 and 1.0 <= (0.5 - CAM_H) / s <= 1.4:  # top face at z = 0.5
            hits.append((0.5 - CAM_H) / s)
        expected.append(min(max(min(hits), 0.5), 5.0))
    assert np.allclose(frame.depth[:, 32], expected, atol=1e-4)


def test_low_box_does_not_hide_the_wall_above_it():
    box = (2.0, 1.5, 2.4, 2.5, 0.0, 0.5, (120, 60, 20), (250, 240, 10))
    cam = camera(make_scene([box]), h=129, w=65)
    frame = cam.render(1.0, 2.0, 0.0, 0.0)
    s = row_slopes(cam)
    above = np.flatnonzero((s > -0.2) & (s < 0.5))  # rays passing over the box to the wall
    assert np.allclose(frame.depth[above, 32], 3.0, atol=1e-4)
    assert (frame.instance[above, 32] == 0).all()
    at_box = np.flatnonzero((s < -0.45) & (s > -0.85))  # rays meeting the box's front face
    assert np.allclose(frame.depth[at_box, 32], 1.0, atol=1e-4)
    assert (frame.instance[at_box, 32] == 5).all()  # box_id 4 -> instance 5


# ---- pitch ----------------------------------------------------------------------------------
def ceiling_pixels(frame: Frame) -> np.ndarray:
    return (frame.rgb == np.array(CEILING_COLOR, np.uint8)).all(axis=-1)


def test_looking_up_shows_the_ceiling():
    cam = camera(make_scene())
    level = cam.render(2.5, 2.0, 0.0, 0.0)  # 1.5 m from the wall: its top edge is out of view
    up = cam.render(2.5, 2.0, 0.0, math.radians(60))
    assert ceiling_pixels(level).sum() == 0
    assert ceiling_pixels(up)[:32].mean() > 0.5
    assert ceiling_pixels(up)[:32].sum() > ceiling_pixels(up)[33:].sum()


def test_looking_down_shows_the_floor_and_a_table_top():
    top_rgb = (250, 240, 10)
    table = (2.0, 1.6, 2.8, 2.4, 0.0, 0.75, (120, 60, 20), top_rgb)
    cam = camera(make_scene([table]))
    pitch = math.radians(-30)
    frame = cam.render(1.0, 2.0, 0.0, pitch)
    shaded_top = np.array([int(c * FACE_SHADE[FACE_TOP] + 0.5) for c in top_rgb], np.uint8)
    on_top = (frame.rgb == shaded_top).all(axis=-1)
    assert on_top.sum() > 20
    # the top is the plane z = 0.75 seen from above: depth (0.75 - h) / b_r in row r
    rows, cols = np.nonzero(on_top)
    v = (32.5 - rows - 0.5) / cam.fy
    b = math.sin(pitch) + v * math.cos(pitch)
    assert np.allclose(frame.depth[rows, cols], (0.75 - CAM_H) / b, atol=1e-4)
    assert (frame.instance[rows, cols] == 5).all()
    bottom = frame.rgb[-1, 32].astype(int)  # floor, possibly on a darker checker tile
    assert any(np.abs(bottom - np.array(FLOOR_RGB) * k).max() <= 1 for k in (1.0, 0.93))


# ---- instances and colours ------------------------------------------------------------------
BOX_AHEAD = (2.5, 1.8, 3.0, 2.2, 0.0, 1.0, (30, 160, 30), (30, 90, 30))


def test_object_in_view_writes_its_instance_id():
    frame = camera(make_scene([BOX_AHEAD])).render(1.0, 2.0, 0.0, 0.0)
    assert set(np.unique(frame.instance)) == {0, 5}
    assert frame.instance[32, 32] == 5


def test_object_behind_a_wall_is_not_seen():
    scene = make_scene([BOX_AHEAD], inner_walls=[(1.8, 0.0, 1.9, 4.0)])
    frame = camera(scene).render(1.0, 2.0, 0.0, 0.0)
    assert (frame.instance == 0).all()
    assert abs(frame.depth[32, 32] - 0.8) < 0.01


def test_columns_follow_the_pinhole_projection():
    # a box to the left: lateral 0.5..1.0 m left, forward 2.0..2.4 m
    box = (3.0, 2.5, 3.4, 3.0, 0.0, 1.0, (30, 160, 30), (30, 90, 30))
    cam = camera(make_scene([box]))
    seen = cam.render(1.0, 2.0, 0.0, 0.0).instance[32] == 5
    x = col_offsets(cam)
    lo, hi = -1.0 / 2.0, -0.5 / 2.4  # extreme corners seen from the camera
    px = 1.0 / cam.fx
    assert seen[(x > lo + px) & (x < hi - px)].all()
    assert not seen[(x < lo - px) | (x > hi + px)].any()


def test_walls_take_the_colour_of_the_viewers_room():
    green = (60, 200, 60)
    rooms = [
        Room(0, "bedroom", 0.0, 0.0, 3.0, 4.0, FLOOR_RGB, WALL_RGB),
        Room(1, "kitchen", 3.1, 0.0, 6.0, 4.0, (90, 90, 90), green),
    ]
    scene = make_scene(size=(6.0, 4.0), inner_walls=[(3.0, 0.0, 3.1, 4.0)], rooms=rooms)
    cam = camera(scene)
    from_a = cam.render(1.0, 2.0, 0.0, 0.0)
    from_b = cam.render(5.0, 2.0, math.pi, 0.0)
    assert tuple(from_a.rgb[32, 32]) == WALL_RGB  # x-facing faces keep full brightness
    assert tuple(from_b.rgb[32, 32]) == green


def test_fog_darkens_with_distance():
    cam = camera(make_scene(), fog=0.12)
    near = cam.render(3.0, 2.0, 0.0, 0.0).rgb[32, 32, 0]  # wall 1 m away
    far = cam.render(1.0, 2.0, 0.0, 0.0).rgb[32, 32, 0]  # 3 m away
    assert abs(int(near) - 200 / 1.12) <= 1 and abs(int(far) - 200 / 1.36) <= 1


def test_visible_fraction():
    frame = camera(make_scene([BOX_AHEAD])).render(1.0, 2.0, 0.0, 0.0)
    fraction = visible_fraction(frame, [5])
    assert fraction == pytest.approx((frame.instance == 5).mean())
    assert 0.0 < fraction < 1.0
    assert visible_fraction(frame, [5, 99]) == fraction
    assert visible_fraction(frame, [99]) == 0.0
    assert visible_fraction(frame, []) == 0.0


# ---- API ------------------------------------------------------------------------------------
@pytest.mark.parametrize("h, w", [(64, 64), (480, 640)])
def test_shapes_and_dtypes(h, w):
    frame = camera(make_scene([BOX_AHEAD]), h=h, w=w).render(1.0, 2.0, 0.3, 0.2)
    assert frame.rgb.shape == (h, w, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (h, w) and frame.depth.dtype == np.float32
    assert frame.instance.shape == (h, w) and frame.instance.dtype == np.int32
    assert 0.5 <= frame.depth.min() and frame.depth.max() <= 5.0


def test_same_pose_gives_identical_frames():
    cam = camera(make_scene([BOX_AHEAD]), h=48, w=64)
    first = cam.render(1.0, 2.0, 0.2, -0.3)
    cam.render(3.0, 1.0, 2.5, 0.5)  # state carried between frames must not leak
    again = cam.render(1.0, 2.0, 0.2, -0.3)
    for name in ("rgb", "depth", "instance"):
        assert np.array_equal(getattr(first, name), getattr(again, name))


def test_render_into_reuses_the_frame():
    cam = camera(make_scene([BOX_AHEAD]))
    frame = cam.new_frame()
    buffers = (frame.rgb, frame.depth, frame.instance)
    assert cam.render_into(frame, 1.0, 2.0, 0.0) is frame
    assert all(
        a is b for a, b in zip((frame.rgb, frame.depth, frame.instance), buffers, strict=True)
    )
    assert np.array_equal(frame.depth, cam.render(1.0, 2.0, 0.0).depth)


@pytest.mark.parametrize(
    "pose", [(1.0, 2.0, 0.0, math.pi / 2), (math.nan, 2.0, 0.0, 0.0), (1.0, 2.0, math.inf, 0.0)]
)
def test_bad_pose_raises(pose):
    with pytest.raises(ValueError, match="pose"):
        camera(make_scene()).render(*pose)


@pytest.mark.parametrize(
    "field, value, match",
    [("hfov", 190.0, "hfov"), ("camera_height", 3.0, "camera_height"), ("min_depth", 6.0, "depth")],
)
def test_bad_config_raises(field, value, match):
    cfg = CameraConfig(**{field: value})
    with pytest.raises(ValueError, match=match):
        Camera(make_scene(), cfg)


def test_bad_colour_raises():
    box = (2.5, 1.8, 3.0, 2.2, 0.0, 1.0, (300, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="box 4 .*0..255"):
        camera(make_scene([box]))


def test_underside_of_an_object_overhead():
    """Standing under a shelf (the camera inside its footprint), looking up shows its bottom."""
    shelf = (1.0, 1.5, 2.0, 2.5, 1.5, 1.6, (30, 160, 30), (30, 90, 30))
    cam = camera(make_scene([shelf]))
    pitch = math.radians(60)
    frame = cam.render(1.5, 2.0, 0.0, pitch)
    rows, cols = np.nonzero(frame.instance == 5)
    assert rows.size > 100
    b = math.sin(pitch) + (32.5 - rows - 0.5) / cam.fy * math.cos(pitch)
    assert np.allclose(frame.depth[rows, cols], np.clip((1.5 - CAM_H) / b, 0.5, 5.0), atol=1e-4)


@pytest.mark.parametrize("pitch", [-60, 60])
def test_steep_pitch_with_a_tall_view(pitch):
    """At 480x640 and 60 degrees the top or bottom rows look past vertical: floor or ceiling."""
    cam = camera(make_scene([BOX_AHEAD]), h=480, w=640)
    frame = cam.render(1.0, 2.0, 0.3, math.radians(pitch))
    edge = frame.rgb[0] if pitch > 0 else frame.rgb[-1]
    if pitch > 0:
        assert (edge == np.array(CEILING_COLOR, np.uint8)).all()
    else:
        assert (frame.instance[-1] == 0).all() and (edge[:, 2] > edge[:, 0]).all()  # blue floor
    assert np.isfinite(frame.depth).all() and 0.5 <= frame.depth.min() <= frame.depth.max() <= 5


def test_render_into_rejects_a_frame_of_the_wrong_shape():
    cam = camera(make_scene())
    wrong = camera(make_scene(), h=32, w=32).new_frame()
    with pytest.raises(ValueError, match=r"frame.rgb .*new_frame"):
        cam.render_into(wrong, 1.0, 2.0, 0.0)


def test_import_does_not_load_numba():
    # numba costs ~0.4 s to import; the kernels import it lazily on the first render
    code = "import sys, clcot_kit.sim.camera; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ---- looks: grain, patterns, lighting (clcot_kit.sim.appearance) -----------------------------
def _wall_ahead(cam: Camera) -> np.ndarray:
    """(H, 3) int colours of the centre column facing the x = 4 wall from (1, 2)."""
    frame = cam.render(1.0, 2.0, 0.0, 0.0)
    rows = np.flatnonzero(np.abs(frame.depth[:, 32] - 3.0) < 1e-3)
    assert rows.size > 30
    return frame.rgb[rows, 32].astype(int)


def test_grain_darkens_by_at_most_its_strength_and_sticks_to_the_surface():
    flat = _wall_ahead(camera(make_scene()))
    cam = camera(make_scene(), grain=0.2)
    grainy = _wall_ahead(cam)
    assert (flat == WALL_RGB).all()
    assert (grainy <= flat).all() and (grainy >= np.floor(0.8 * flat) - 1).all()
    assert len({tuple(p) for p in grainy}) > 10  # not one flat colour
    # the grain belongs to the wall: the same wall point keeps its value from another pose
    near = cam.render(2.0, 2.0, 0.0, 0.0)
    far = cam.render(1.0, 2.0, 0.0, 0.0)
    assert np.array_equal(near.rgb[32, 32], far.rgb[32, 32])  # both see wall point (4, 2, 0.88)


def _patterned(pattern: str, size: float) -> Scene:
    scene = make_scene([(2.0, 1.0, 2.4, 3.0, 0.0, 2.0, (200, 200, 200), (200, 200, 200))])
    box = scene.boxes[-1]
    scene.boxes[-1] = Box(**{**box.__dict__, "pattern": pattern, "pattern_size": size})
    return scene


@pytest.mark.parametrize(
    "pattern, size, axis",
    [("panels", 0.3, "columns"), ("slats", 0.2, "columns"), ("seams", 0.25, "rows"),
     ("stripes", 0.2, "rows"), ("weave", 0.1, "both"), ("tiles", 0.2, "both")],
)  # fmt: skip
def test_patterns_vary_along_their_axis_only(pattern, size, axis):
    cam = camera(_patterned(pattern, size), h=97, w=97)
    frame = cam.render(1.0, 2.0, 0.0, 0.0)  # the face at x = 2 fills the middle of the view
    face = frame.rgb[30:70, 30:70, 0].astype(int)
    assert (frame.instance[30:70, 30:70] == 5).all() and face.max() == 200
    varies_in_rows = np.ptp(face, axis=0).max() > 0  # some column changes from row to row
    varies_in_cols = np.ptp(face, axis=1).max() > 0
    assert (varies_in_rows, varies_in_cols) == {
        "columns": (False, True), "rows": (True, False), "both": (True, True)
    }[axis]  # fmt: skip


def test_unknown_pattern_or_missing_size_raises():
    with pytest.raises(ValueError, match="unknown pattern 'zebra'.*plain"):
        camera(_patterned("zebra", 0.1))
    with pytest.raises(ValueError, match="'seams' needs pattern_size"):
        camera(_patterned("seams", 0.0))


def test_lighting_scales_colours_and_turns_the_side_shades():
    from dataclasses import replace

    from clcot_kit.sim.scene import Lighting

    scene = make_scene()
    lit = replace(scene, lighting=Lighting((1.0, 0.5, 0.25), 0.8, 0.5 * math.pi, (0.5,)))
    ahead = camera(lit).render(1.0, 2.0, 0.0, 0.0).rgb[32, 32].astype(int)  # an x-facing wall
    # tint x intensity x room gain, and at azimuth 90 degrees x-facing sides get the low shade
    expected = np.array(WALL_RGB) * np.array([1.0, 0.5, 0.25]) * 0.8 * 0.5 * 0.78
    assert np.abs(ahead - expected).max() <= 1
    side = camera(lit).render(2.0, 1.0, 0.5 * math.pi, 0.0).rgb[32, 32].astype(int)  # y-facing
    assert np.abs(side - expected / 0.78).max() <= 1
