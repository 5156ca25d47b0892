from __future__ import annotations

import math

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.core.config import SensorNoiseConfig
from clcot_kit.sim.env import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT

TINY = ck.get_preset("tiny")
ACTIONS = [MOVE_FORWARD, MOVE_FORWARD, TURN_LEFT, MOVE_FORWARD, TURN_RIGHT, LOOK_DOWN, LOOK_UP]


def _env(**noise) -> ck.ObjectNavEnv:
    preset = ck.get_preset("tiny", noise=SensorNoiseConfig(**noise))
    return ck.ObjectNavEnv(preset=preset, split="val")


def _rollout(env: ck.ObjectNavEnv, n: int = 28, seed: int = 2):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for i in range(n):
        obs, *_, terminated, truncated, _ = env.step(ACTIONS[i % len(ACTIONS)])
        out.append(obs)
        if terminated or truncated:
            break
    return out


def test_off_by_default_and_exact():
    env = ck.ObjectNavEnv(preset=TINY, split="val")
    assert not TINY.noise.enabled and env.noise is None
    obs = _rollout(env)[-1]
    assert np.array_equal(obs["rgb"], env.frame.rgb)
    assert np.array_equal(obs["depth"][..., 0], env.frame.depth)


def test_rgb_grain_has_its_std_and_leaves_the_world_frame_clean():
    env = _env(rgb_std=8.0)
    obs = _rollout(env, n=3)[-1]
    diff = obs["rgb"].astype(float) - env.frame.rgb.astype(float)
    inside = (env.frame.rgb > 30).all(-1) & (env.frame.rgb < 225).all(-1)  # not clipped
    assert 7.0 < diff[inside].std() < 9.0 and abs(diff[inside].mean()) < 0.5
    clean = ck.ObjectNavEnv(preset=TINY, split="val")
    _rollout(clean, n=3)
    assert np.array_equal(env.frame.rgb, clean.frame.rgb)  # the success check sees exact pixels


def test_depth_noise_is_relative_and_stays_in_range():
    env = _env(depth_std=0.05)
    obs = _rollout(env, n=3)[-1]
    noisy, exact = obs["depth"][..., 0], env.frame.depth
    cam = TINY.camera
    assert cam.min_depth <= noisy.min() and noisy.max() <= cam.max_depth
    inside = (exact > 0.7) & (exact < 3.5)
    assert 0.04 < (noisy[inside] / exact[inside] - 1).std() < 0.06


def test_odometry_drift_accumulates_only_when_the_agent_moves_or_turns():
    exact, drifting = _rollout(_env()), _rollout(_env(odometry_std=0.1, compass_std=3.0))
    gps_error = [np.linalg.norm(a["gps"] - b["gps"]) for a, b in zip(exact, drifting, strict=True)]
    compass_error = [
        abs(a["compass"][0] - b["compass"][0]) for a, b in zip(exact, drifting, strict=True)
    ]
    assert gps_error[0] == 0.0 and compass_error[0] == 0.0  # the belief starts exact
    assert gps_error[-1] > 0.01 and compass_error[-1] > math.radians(0.5)
    tilts = [i for i in range(1, len(drifting)) if ACTIONS[(i - 1) % len(ACTIONS)] in (4, 5)]
    for i in tilts:  # a tilt moves no wheel: the belief is unchanged
        assert np.array_equal(drifting[i]["gps"], drifting[i - 1]["gps"])
        assert np.array_equal(drifting[i]["compass"], drifting[i - 1]["compass"])


def test_same_episode_same_noise_in_any_env():
    knobs = dict(rgb_std=5.0, depth_std=0.02, odometry_std=0.05, compass_std=1.0)
    a, b = _rollout(_env(**knobs)), _rollout(_env(**knobs))
    for x, y in zip(a, b, strict=True):
        assert all(np.array_equal(x[k], y[k]) for k in x)
    c = _rollout(_env(**knobs), seed=5)  # another episode draws other noise
    assert not np.array_equal(a[1]["rgb"], c[1]["rgb"])


@pytest.mark.parametrize("field, value", [("rgb_std", -1.0), ("compass_std", math.nan)])
def test_bad_knob_names_the_field(field, value):
    with pytest.raises(
        ValueError, match=rf"noise\.{field} = .* is not allowed \(a finite number >= 0\)"
    ):
        ck.get_preset("tiny", noise=SensorNoiseConfig(**{field: value}))
