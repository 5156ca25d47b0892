from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import clcot_kit as ck
from clcot_kit.core.config import goal_reach
from clcot_kit.demos.collect import plant_bad_start
from clcot_kit.sim.env import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT

TINY = ck.get_preset("tiny")


@pytest.fixture(scope="module")
def env():
    return ck.ObjectNavEnv(preset=TINY, split="val")


def test_registered_and_passes_env_checker():
    made = gym.make(ck.ENV_ID, preset="tiny", split="val")
    check_env(made.unwrapped, skip_render_check=True)
    obs, info = made.reset(seed=0)
    assert set(obs) == {"rgb", "depth", "gps", "compass", "objectgoal"}
    assert obs["rgb"].shape == (64, 64, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].dtype == np.float32
    assert 0.5 <= obs["depth"].min() and obs["depth"].max() <= 5.0
    for key in ("distance_to_goal", "success", "spl", "soft_spl", "collisions", "path_length"):
        assert key in info


def test_same_seed_same_rollout(env):
    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        frames = [obs["rgb"].copy()]
        rng = np.random.default_rng(seed)
        for _ in range(40):
            obs, *_ = env.step(int(rng.integers(1, 6)))
            frames.append(obs["rgb"].copy())
        return np.stack(frames), env.episode

    a, ep_a = rollout(3)
    b, ep_b = rollout(3)
    assert ep_a == ep_b and np.array_equal(a, b)
    c, ep_c = rollout(4)
    assert ep_c != ep_a


def _open_pose(env, rng):
    """A pose with 1 m of free space ahead, found with the physics itself."""
    world = env.world
    for _ in range(500):
        x, y = world.navgrid.sample_navigable(rng, 1)[0]
        h = float(rng.uniform(-math.pi, math.pi))
        nx, ny, hit = world.physics.move(x, y, h, 1.0)
        if not hit:
            return float(x), float(y), h
    raise AssertionError("no open pose found")


def test_action_semantics(env):
    env.reset(seed=1)
    x, y, h = _open_pose(env, np.random.default_rng(0))
    env.pose = (x, y, h, 0.0)
    env.step(MOVE_FORWARD)
    nx, ny, nh, npitch = env.pose
    assert math.hypot(nx - x, ny - y) == pytest.approx(0.25, abs=1e-6)
    assert math.atan2(ny - y, nx - x) == pytest.approx(h, abs=1e-6) and nh == h
    env.step(TURN_LEFT)
    assert math.remainder(env.pose[2] - h - math.radians(30), 2 * math.pi) == pytest.approx(0)
    env.step(TURN_RIGHT)
    env.step(TURN_RIGHT)
    assert math.remainder(env.pose[2] - h + math.radians(30), 2 * math.pi) == pytest.approx(0)
    before = env.pose
    env.step(LOOK_UP)
    assert env.pose[:3] == before[:3] and env.pose[3] == pytest.approx(math.radians(30))
    for _ in range(4):
        env.step(LOOK_DOWN)
    assert env.pose[:3] == before[:3] and env.pose[3] == pytest.approx(math.radians(-60))


def _obstacles(scene, agent):
    return [b for b in scene.boxes if b.is_obstacle(agent.height)]


def test_collision_fuzz_20k_actions_20_scenes():
    preset = ck.get_preset("tiny", splits=replace(TINY.splits, n_train_scenes=20))
    env = ck.ObjectNavEnv(preset=preset, split="train")
    rng = np.random.default_rng(0)
    radius, steps = preset.agent.radius, 0
    for scene_id in ck.scene_ids(preset.splits)["train"]:
        world = ck.get_world(scene_id, preset)
        category = world.reachable_categories()[0]
        env.reset(options={"episode": world.sample_episode(category, rng)})
        obstacles = _obstacles(world.scene, preset.agent)
        for _ in range(1000):
            # mostly forward moves, so the agent pushes into walls and furniture often
            action = int(rng.choice([1, 1, 1, 2, 3, 4, 5]))
            _, _, _, truncated, info = env.step(action)
            x, y, h, p = env.pose
            assert all(math.isfinite(v) for v in env.pose)
            assert math.isfinite(info["distance_to_goal"])
            assert min(b.distance_to(x, y) for b in obstacles) >= radius - 1e-6
            steps += 1
            if truncated:
                env.reset(options={"episode": env.episode})
    assert steps >= 20_000


def test_replay_of_a_record_is_exact(env):
    env.reset(seed=5)
    record = env.episode
    actions = [1, 1, 2, 1, 3, 1, 1, 4, 5, 1]
    first = [env.step(a)[0]["depth"] for a in actions]
    env.reset(seed=99)  # a different episode in between
    obs, _ = env.reset(options={"episode": record.to_dict()})
    assert tuple(obs["gps"]) == (0.0, 0.0)
    second = [env.step(a)[0]["depth"] for a in actions]
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))


def _goal_pose(world, category):
    reach = goal_reach(world.preset.agent, world.preset.task)
    mask = world.navgrid.goal_mask(world.scene, category, reach)
    rows, cols = np.nonzero(mask)
    for r, c in zip(rows, cols, strict=True):
        x, y = world.navgrid.cell_to_world(r, c)
        if world.physics.is_free(x, y) and world.edge_distance(category, x, y) <= 0.15:
            box = min(world.targets(category), key=lambda b: b.distance_to(x, y))
            bx = min(max(x, box.x0), box.x1)
            by = min(max(y, box.y0), box.y1)
            return x, y, math.atan2(by - y, bx - x)
    raise AssertionError("no goal pose")


def test_success_needs_stop_near_and_visible(env):
    env.reset(seed=2)
    world, target = env.world, env.target
    x, y, facing = _goal_pose(world, target)
    env.pose = (x, y, facing, math.radians(-30))  # look a little down: low objects are in view
    _, reward, terminated, _, info = env.step(STOP)
    assert terminated and info["success"] and info["distance_to_goal"] < 0.1
    assert reward > 2.0
    env.reset(options={"episode": env.episode})
    env.pose = (x, y, facing + math.pi, 0.0)  # near but facing away: not visible
    _, _, terminated, _, info = env.step(STOP)
    assert terminated and not info["success"]


def test_reward_tracks_distance(env):
    env.reset(seed=7)
    total, d0 = 0.0, env.distance_to_goal
    for a in [1, 1, 2, 1, 1, 3, 1]:
        _, r, *_ = env.step(a)
        total += r
    expected = d0 - env.distance_to_goal + 7 * TINY.task.slack_reward
    assert total == pytest.approx(expected, abs=1e-9)


def test_truncates_at_max_steps():
    preset = ck.get_preset("tiny", task=replace(TINY.task, max_steps=5))
    env = ck.ObjectNavEnv(preset=preset, split="val")
    env.reset(seed=0)
    flags = [env.step(TURN_LEFT)[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]


def test_render_rgb_array():
    env = ck.ObjectNavEnv(preset=TINY, split="val", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(MOVE_FORWARD)
    image = env.render()
    assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8


@pytest.mark.parametrize(
    "change, message",
    [
        ({"object_category": "dragon"}, "dragon"),
        ({"scene_id": "house_999"}, "house_999"),
        ({"preset": "paper"}, "preset"),
        ({"start_position": (-50.0, -50.0)}, "start_position"),
        ({"geodesic_distance": 99.0}, "geodesic_distance"),  # recorded in another house
    ],
)
def test_bad_episodes_are_named(env, change, message):
    env.reset(seed=0)
    bad = replace(env.episode, **change)
    with pytest.raises(ValueError, match=message):
        env.reset(options={"episode": bad})


def test_gps_and_compass_follow_habitat(env):
    """Habitat's GPS is (forward, right) in the start frame; its compass is counter-clockwise."""
    env.reset(seed=1)
    x, y, h = _open_pose(env, np.random.default_rng(3))
    start = replace(env.episode, start_position=(x, y), start_heading=h)
    d0 = env.world.distance_to_goal(env.target, x, y)
    env.reset(options={"episode": replace(start, geodesic_distance=d0)})
    obs, *_ = env.step(MOVE_FORWARD)
    assert obs["gps"] == pytest.approx([0.25, 0.0], abs=1e-5) and obs["compass"][0] == 0.0
    for _ in range(3):
        obs, *_ = env.step(TURN_LEFT)  # now facing the start's left
    assert obs["compass"][0] == pytest.approx(math.pi / 2, abs=1e-5)
    x1, y1 = env.pose[:2]
    _, _, blocked = env.world.physics.move(x1, y1, env.pose[2], 0.25)
    if not blocked:
        obs, *_ = env.step(MOVE_FORWARD)
        assert obs["gps"] == pytest.approx([0.25, -0.25], abs=1e-5)  # left is negative right


def test_step_after_the_end_raises(env):
    env.reset(seed=0)
    env.step(STOP)
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(MOVE_FORWARD)
    env.reset(seed=0)  # a reset starts a new episode
    env.step(MOVE_FORWARD)


def test_bad_arguments_are_named(env):
    with pytest.raises(ValueError, match="unknown split"):
        ck.ObjectNavEnv(preset=TINY, split="test")
    with pytest.raises(ValueError, match="categories"):
        ck.ObjectNavEnv(preset=TINY, categories="some")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an int in 0\.\.5 \(stop, .*\), got 6"):
        env.step(6)
    with pytest.raises(ValueError, match="must be an EpisodeRecord or a dict"):
        env.reset(options={"episode": "runs/tiny/episodes/val.jsonl"})


@pytest.mark.parametrize(
    "action, shown",
    [
        (0.7, "0.7"),
        (float("nan"), "nan"),
        (float("inf"), "inf"),
        (np.array([1]), "array([1])"),
        (True, "True"),
        ("1", "'1'"),
    ],
)
def test_a_non_int_action_is_refused_and_changes_nothing(env, action, shown):
    env.reset(seed=0)
    pose = env.pose
    with pytest.raises(ValueError) as err:
        env.step(action)
    names = ", ".join(ck.ACTION_NAMES)
    assert str(err.value) == f"action must be an int in 0..5 ({names}), got {shown}"
    assert (env.steps, env.pose, env.over, env.trajectory.actions) == (0, pose, False, [])


@pytest.mark.parametrize("action", [1, np.int64(1)])
def test_int_and_numpy_int_actions_step(env, action):
    env.reset(seed=0)
    env.step(action)
    assert env.steps == 1 and env.trajectory.actions == [1]
    assert type(env.trajectory.actions[0]) is int  # stored as a plain int: JSON-ready


def _planted_start(preset, kind):
    """A raw episode whose start demo collection planted on furniture (kind as in collect)."""
    rng = np.random.default_rng(0)
    for scene_id in ck.scene_ids(preset.splits)["train"]:
        world = ck.get_world(scene_id, preset)
        for category in world.reachable_categories():
            good = world.sample_episode(category, rng, episode_id=f"raw_{scene_id}")
            planted = plant_bad_start(world, good, kind, rng)
            if planted is not None:
                return planted
    raise AssertionError(f"no {kind} could be planted in the tiny training houses")


def test_reward_is_finite_on_an_unreachable_planted_start():
    """No progress term while a distance is infinite: inf - inf would make every reward NaN."""
    preset = ck.get_preset("tiny")
    episode = _planted_start(preset, "unreachable_start")
    assert episode.geodesic_distance == -1.0
    env = ck.ObjectNavEnv(preset=preset, max_steps=12)
    _, info = env.reset(options={"episode": episode, "check_start": False})
    assert math.isinf(info["distance_to_goal"])
    rewards = []
    for action in [1, 2, 1, 3, 1, 1, 4, 5, 1, 2, 1, 1]:
        _, reward, _, truncated, info = env.step(action)
        rewards.append(reward)
    assert truncated and all(math.isfinite(r) for r in rewards)
    assert rewards == [preset.task.slack_reward] * 12  # stuck on furniture: slack alone
    assert math.isinf(info["distance_to_goal"]) and info["spl"] == info["soft_spl"] == 0.0


def test_reward_counts_progress_only_between_finite_distances(env):
    env.reset(seed=7)
    env.distance_to_goal = math.inf  # as if the last pose had been off the grid
    _, reward, *_ = env.step(MOVE_FORWARD)
    assert reward == TINY.task.slack_reward and math.isfinite(env.distance_to_goal)
    before = env.distance_to_goal
    _, reward, *_ = env.step(MOVE_FORWARD)  # both finite again: progress counts
    progress = before - env.distance_to_goal
    assert progress != 0.0 and reward == pytest.approx(progress + TINY.task.slack_reward)


def test_checking_an_episode_changes_nothing(env):
    env.reset(seed=0)
    running = (env.world, env.episode, env.pose)
    other_scene = next(s for s in env.scene_pool if s != env.episode.scene_id)
    other = ck.get_world(other_scene, TINY)
    record = other.sample_episode(other.reachable_categories()[0], np.random.default_rng(1))
    world, d0 = env._check_episode(record)
    assert world is other and d0 == pytest.approx(record.geodesic_distance, abs=0.01)
    assert (env.world, env.episode, env.pose) == running  # the running episode is untouched
    with pytest.raises(ValueError, match="geodesic_distance"):
        env.reset(options={"episode": replace(record, geodesic_distance=99.0)})
    assert (env.world, env.episode, env.pose) == running  # a refused reset keeps it too
    env.step(MOVE_FORWARD)  # and it still runs


def test_raw_starts_need_check_start_off():
    preset = ck.get_preset("tiny")
    world = ck.get_world("house_000", preset)
    box = max(
        (b for b in world.scene.objects if b.is_obstacle(preset.agent.height)),
        key=lambda b: min(b.x1 - b.x0, b.y1 - b.y0),
    )
    category = world.reachable_categories()[0]
    good = world.sample_episode(category, np.random.default_rng(0), episode_id="raw")
    inside = replace(good, start_position=box.center, geodesic_distance=-1.0)
    env = ck.ObjectNavEnv(preset=preset, max_steps=7)
    with pytest.raises(ValueError, match="inside a wall or an object"):
        env.reset(options={"episode": inside})
    obs, info = env.reset(options={"episode": inside, "check_start": False})
    assert math.isinf(info["distance_to_goal"]) and info["spl"] == 0.0
    for _ in range(7):
        obs, _, terminated, truncated, info = env.step(MOVE_FORWARD)
    assert truncated and not terminated and info["steps"] == 7  # max_steps overrides the task's
    with pytest.raises(ValueError, match="geodesic_distance"):  # -1 must mean unreachable
        env.reset(options={"episode": replace(good, geodesic_distance=-1.0), "check_start": False})


def _spot_under_a_wall_mounted_object(preset):
    """(scene id, box, x, y): a free pose whose body reaches under a wall-mounted object."""
    for scene_id in ck.scene_ids(preset.splits)["train"]:
        world = ck.get_world(scene_id, preset)
        for box in (b for b in world.scene.objects if not b.is_obstacle(preset.agent.height)):
            cx, cy = box.center
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                for k in range(60):  # walk out of the wall until the body fits
                    x, y = cx + 0.01 * k * dx, cy + 0.01 * k * dy
                    if world.physics.is_free(x, y):
                        break
                if world.physics.is_free(x, y) and box.distance_to(x, y) < preset.agent.radius:
                    return scene_id, box, x, y
    return None


def test_standing_under_a_wall_mounted_target_can_succeed():
    preset = ck.get_preset("tiny")
    spot = _spot_under_a_wall_mounted_object(preset)
    if spot is None:
        pytest.skip("no free spot under a wall-mounted object in the tiny houses")
    scene_id, box, x, y = spot
    env = ck.ObjectNavEnv(preset=preset, scenes=[scene_id])
    env.reset(seed=0)
    facing = math.atan2(box.center[1] - y, box.center[0] - x)
    up = math.radians(preset.agent.max_pitch)
    env.target = box.category
    for heading, pitch, expected in ((facing, up, True), (facing + math.pi, 0.0, False)):
        env.pose = (x, y, heading, pitch)
        env.frame = env.world.camera.render(*env.pose)  # what a step to this pose would render
        seen = ck.sim.camera.visible_fraction(env.frame, [box.box_id + 1])
        # the body reaches under the object: its edge distance is clamped to 0, so only sight
        # decides, and looking up at it succeeds while facing away does not
        assert (seen >= preset.task.min_visible_fraction) is expected
        assert env.would_succeed() is expected
