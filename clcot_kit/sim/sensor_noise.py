"""Sensor noise for the environment's observations: RGB grain, depth noise, odometry drift.

What each knob means, and why all are off by default, is in clcot_kit.core.config_sensors. This
module holds the state that must persist over an episode: the agent's *believed* pose, which
starts exact and then accumulates an error with every move and turn (dead reckoning), and the
episode's own generator. The env hands it the true pose after every step; it hands back the
noisy observation. The true pose, the frame the world renders and the success check never see
the noise.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from clcot_kit.core.config_sensors import SensorNoiseConfig


class SensorNoise:
    """Noisy sensors for one env: `reset` per episode, `step` per action, `apply` per frame."""

    def __init__(self, cfg: SensorNoiseConfig, seed: int, min_depth: float, max_depth: float):
        self.cfg, self.seed = cfg, int(seed)
        self.depth_range = (float(min_depth), float(max_depth))
        self.rng = np.random.default_rng(self.seed)
        self.believed = (0.0, 0.0, 0.0)

    def reset(self, episode_id: str, pose: tuple[float, float, float, float]) -> None:
        """Start an episode at the true `pose` (x, y, heading, pitch): the belief starts exact."""
        # crc32, not hash(): Python salts str hashes per process, which would break determinism
        self.rng = np.random.default_rng([self.seed, zlib.crc32(episode_id.encode())])
        self.believed = (pose[0], pose[1], pose[2])

    def step(self, before: tuple[float, ...], after: tuple[float, ...]) -> None:
        """Dead-reckon one action from the true poses before and after it."""
        bx, by, bh = self.believed
        moved = math.hypot(after[0] - before[0], after[1] - before[1])
        turned = _wrap(after[2] - before[2])
        if moved == 0.0 and turned == 0.0:
            return  # a tilt or a blocked move: the wheels did not turn, odometry is exact
        cfg = self.cfg
        bh = _wrap(bh + turned + math.radians(cfg.compass_std) * self.rng.standard_normal())
        scale_error, side_error = cfg.odometry_std * self.rng.standard_normal(2)
        along, across = moved * (1.0 + scale_error), moved * side_error
        # the believed move follows the believed heading: a heading error bends the whole path
        bx += along * math.cos(bh) + across * math.sin(bh)
        by += along * math.sin(bh) - across * math.cos(bh)
        self.believed = (bx, by, bh)

    def apply(self, obs: dict) -> dict:
        """Add image noise to `obs` in place (its arrays are the env's fresh copies); return it."""
        cfg = self.cfg
        if cfg.rgb_std > 0:
            rgb = obs["rgb"].astype(np.float32)  # (H, W, 3)
            rgb += cfg.rgb_std * self.rng.standard_normal(rgb.shape, dtype=np.float32)
            obs["rgb"] = np.clip(rgb + 0.5, 0, 255).astype(np.uint8)
        if cfg.depth_std > 0:
            depth = obs["depth"]  # (H, W, 1) float32
            depth *= 1.0 + cfg.depth_std * self.rng.standard_normal(depth.shape, np.float32)
            np.clip(depth, *self.depth_range, out=depth)
        return obs


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi
