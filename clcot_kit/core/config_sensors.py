"""Sensor noise knobs (clcot_kit.sim.sensor_noise): off by default, documented one by one.

The paper's §II names the weakness of modular pipelines: "their reliance on accurate localization
and mapping". A real robot's depth camera is noisy, its RGB has grain, and its pose comes from
odometry that drifts. These knobs add each to the environment's *observations* only: the world,
the success check and the demonstrators (which stand for people, who are not fooled by sensor
noise) keep the exact values. A later issue sweeps them to show which methods need exact maps.

Every draw comes from a generator seeded by the preset seed and the episode id, so an episode
gives the same noisy observations however episodes are ordered or split over workers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


@dataclass(frozen=True)
class SensorNoiseConfig:
    """Noise added to `rgb`, `depth`, `gps` and `compass` observations. All zero: exact sensors."""

    rgb_std: float = 0.0
    """Std of Gaussian noise added to every RGB channel, in 0-255 units, fresh each frame (sensor
    grain). 0 = off. 5-10 is visible grain; the image is clipped back to 0..255."""
    depth_std: float = 0.0
    """Relative std of depth noise: each depth pixel is multiplied by (1 + N(0, depth_std)), then
    clipped to the camera's range, so the error grows with distance as in stereo and
    time-of-flight sensors. 0 = off; 0.02 is a good RGB-D camera, 0.05 a poor one."""
    odometry_std: float = 0.0
    """Std of the error per forward move, as a fraction of the distance moved, both along and
    across the heading; it accumulates into `gps` (dead reckoning drifts). 0 = off; 0.05 gives
    metres of drift over a 500-step episode."""
    compass_std: float = 0.0
    """Std of the heading error added by every turn and move, degrees; it accumulates into
    `compass` and skews later gps increments too. 0 = off; 1-2 degrees is a cheap IMU."""

    @property
    def enabled(self) -> bool:
        """True if any knob is on (when none is, the env skips the noise code entirely)."""
        return any(getattr(self, f.name) != 0.0 for f in fields(self))


def check_noise_config(cfg: SensorNoiseConfig) -> SensorNoiseConfig:
    """ValueError naming the field when a knob is negative, NaN or infinite."""
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise ValueError(f"noise.{f.name} = {value!r} is not allowed (a finite number >= 0)")
    return cfg
