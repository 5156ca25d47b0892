"""Pictures of camera frames with matplotlib: RGB and depth, instance outlines, and the pitch
approximation of the renderer made visible.

- `show_depth` draws depth on one fixed scale in metres (the camera's clip range), so frames of
  different steps compare; `depth_colorbar` gives one such image, or a row of them, a colour bar.
  `show_rgbd` puts RGB beside it.
- `outline_instances` outlines the pixels of given objects (`Frame.instance`), what the success
  test and the simulated detector count as seeing them.
- `project_points` maps world points to pixels two ways: as a true pinhole camera, and as the
  kit's renderer does (`clcot_kit.sim.camera`: each column keeps the level camera's azimuth at
  every pitch). `plot_room_edges` draws a room's floor and ceiling edges both ways over a frame:
  identical at pitch 0, apart at +-30 degrees, the pitch one look_up or look_down gives.

Re-exported by `clcot_kit.sim.viz`; matplotlib is imported inside the functions only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.image import AxesImage

    from clcot_kit.core.config import CameraConfig

DEPTH_CMAP = "magma_r"  # near = bright, like the grey depth of the widgets' pictures


class FrameLike(Protocol):
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, metres
    instance: np.ndarray  # (H, W) int32, box_id + 1


# ---- frames -----------------------------------------------------------------------------------
def show_depth(
    ax: Axes, depth: np.ndarray, depth_range: tuple[float, float] = (0.5, 5.0), colorbar=True
) -> AxesImage:
    """A depth image on a fixed scale in metres (the camera's clip range, so frames compare) with
    a colour bar unless `colorbar=False` (then give a row of them one with `depth_colorbar`)."""
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:  # the env's obs["depth"] is (H, W, 1)
        depth = depth[..., 0]
    lo, hi = depth_range
    if depth.ndim != 2 or not lo < hi:
        raise ValueError(
            f"depth must be (H, W) with depth_range lo < hi, got {depth.shape}, {lo, hi}"
        )
    image = ax.imshow(depth, cmap=DEPTH_CMAP, vmin=lo, vmax=hi)
    ax.set_xticks([])
    ax.set_yticks([])
    if colorbar:
        depth_colorbar(image, ax)
    return image


def outline_instances(ax: Axes, instance: np.ndarray, ids: Sequence[int], color="red", lw=1.5):
    """Outline, over a frame shown with imshow, the pixels of the given instance ids (box_id + 1,
    `Frame.instance`): what a detector or the success test counts as that object."""
    shown = np.isin(np.asarray(instance), np.asarray(ids, dtype=np.int64))
    if shown.any():  # contour warns on a constant image
        ax.contour(shown.astype(float), levels=[0.5], colors=[color], linewidths=lw)
    return shown


def depth_colorbar(image: AxesImage, ax: Axes | Sequence[Axes]):
    """One colour bar in metres for a depth image, beside `ax` (one Axes or several sharing it)."""
    return image.axes.figure.colorbar(image, ax=ax, label="depth (m)", fraction=0.046, pad=0.04)


def show_rgbd(
    frame: FrameLike,
    ax: Sequence[Axes] | None = None,
    title: str | None = None,
    depth_range: tuple[float, float] = (0.5, 5.0),
) -> tuple[Axes, Axes]:
    """RGB and depth side by side, depth with a colour bar in metres; returns (ax_rgb, ax_depth).

    `ax` may be a pair of Axes to draw into; by default a new 1x2 figure is made. `depth_range`
    fixes the colour scale (default: Habitat's clip range, the kit's camera default).
    """
    rgb, depth = np.asarray(frame.rgb), np.asarray(frame.depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"frame.rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"frame.depth must be (H, W) = {rgb.shape[:2]}, got {depth.shape}")
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    if len(ax) != 2:
        raise ValueError(f"show_rgbd draws into two Axes (RGB, depth), got {len(ax)}")
    ax_rgb, ax_depth = ax
    ax_rgb.imshow(rgb)
    ax_rgb.set_title(f"{title}: RGB" if title else "RGB")
    ax_rgb.set_xticks([])
    ax_rgb.set_yticks([])
    show_depth(ax_depth, depth, depth_range)
    ax_depth.set_title("depth")
    return ax_rgb, ax_depth


# ---- the camera's pitch approximation ---------------------------------------------------------
def project_points(
    points: np.ndarray, pose: Sequence[float], camera: CameraConfig, exact: bool = True
) -> np.ndarray:
    """Pixel (column, row) of world points (N, 3) seen from pose (x, y, heading, pitch): (N, 2),
    NaN where a point is behind the camera.

    `exact=True` is a true pinhole camera. `exact=False` is what the kit's renderer does
    (`clcot_kit.sim.camera`): the column from the level camera's azimuth, the row from the
    elevation in that column's vertical plane, rotated by the pitch. The two agree at pitch 0; at
    +-30 degrees (one look_up or look_down) a straight floor or ceiling edge that runs obliquely
    across the view comes out bent."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    x, y, heading, pitch = (float(v) for v in np.asarray(pose, dtype=float).ravel()[:4])
    fx = 0.5 * camera.width / math.tan(0.5 * math.radians(camera.hfov))
    fwd = (pts[:, 0] - x) * math.cos(heading) + (pts[:, 1] - y) * math.sin(heading)
    right = (pts[:, 0] - x) * math.sin(heading) - (pts[:, 1] - y) * math.cos(heading)
    up = pts[:, 2] - camera.camera_height
    with np.errstate(divide="ignore", invalid="ignore"):
        if exact:
            depth = fwd * math.cos(pitch) + up * math.sin(pitch)
            u, v = right / depth, (up * math.cos(pitch) - fwd * math.sin(pitch)) / depth
            behind = depth <= 1e-6
        else:
            u, elevation = right / fwd, np.arctan2(up, fwd) - pitch
            v = np.tan(elevation)
            behind = (fwd <= 1e-6) | (np.abs(elevation) >= 0.5 * math.pi)
    cols = 0.5 * camera.width - 0.5 + fx * u  # pixel centres are at integers, as imshow draws
    rows = 0.5 * camera.height - 0.5 - fx * v  # square pixels: fy = fx
    out = np.stack([cols, rows], axis=1)
    out[behind] = np.nan
    return out


def plot_room_edges(
    ax: Axes,
    rect: Sequence[float],
    wall_height: float,
    pose: Sequence[float],
    camera: CameraConfig,
    exact: bool = True,
    **line_kwargs,
) -> np.ndarray:
    """Draw the floor and ceiling edges of a room's walls (`rect` = x0, y0, x1, y1) over a frame,
    as `project_points` maps them; returns the projected points (8 edges x 200 samples, 2)."""
    x0, y0, x1, y1 = rect
    corners = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)], dtype=float)
    t = np.linspace(0.0, 1.0, 200)[None, :, None]
    xy = corners[:-1, None] + t * (corners[1:, None] - corners[:-1, None])  # (4, 200, 2) walls
    edges = [np.concatenate([xy, np.full((*xy.shape[:2], 1), z)], axis=2) for z in (0, wall_height)]
    pixels = project_points(np.concatenate(edges), pose, camera, exact).reshape(8, -1, 2)
    kwargs = {"color": "white", "lw": 1.2, **line_kwargs}
    for i, edge in enumerate(pixels):
        ax.plot(*edge.T, **{**kwargs, "label": kwargs.get("label") if i == 0 else None})
    ax.set_xlim(-0.5, camera.width - 0.5)
    ax.set_ylim(camera.height - 0.5, -0.5)
    return pixels
