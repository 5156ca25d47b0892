"""The shortest-path oracle and the steering it shares with the searcher."""

from __future__ import annotations

import math

import numpy as np

import clcot_kit as ck
from clcot_kit.demos.oracle import ShortestPathOracle
from clcot_kit.demos.steering import descend, turn_towards
from clcot_kit.sim.env import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT
from clcot_kit.sim.world import sample_episodes

PRESET = ck.get_preset("tiny")


def test_oracle_succeeds_near_the_geodesic_bound():
    episodes = sample_episodes(PRESET, ck.scene_ids(PRESET.splits)["val"], 4, 1, prefix="o_")
    env = ck.ObjectNavEnv(preset=PRESET)
    oracle = ShortestPathOracle()
    for ep in episodes:
        obs, info = env.reset(options={"episode": ep})
        oracle.reset(ep, env)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(oracle.act(obs, info))
            done = terminated or truncated
        assert terminated and info["success"], ep.episode_id
        # it cannot beat the geodesic distance, and it follows it closely
        assert info["path_length"] >= ep.geodesic_distance - 0.3
        assert info["spl"] > 0.75


def test_descend_points_downhill_and_stops_at_the_bottom():
    world = ck.get_world("house_000", PRESET)
    category = world.reachable_categories()[0]
    field = world.goal_field(category)
    rows, cols = np.nonzero(np.isfinite(field) & (field > 2.0))
    x, y = world.navgrid.cell_to_world(int(rows[0]), int(cols[0]))
    pose = (x, y, 0.0, 0.0)
    for _ in range(200):  # walk with descend alone; each forward step must get closer
        action = descend(world.navgrid, world.physics, field, pose)
        if action is None:
            break
        x, y, h, p = pose
        if action == MOVE_FORWARD:
            nx, ny, _ = world.physics.move(x, y, h, 0.25)
            assert world.distance_to_goal(category, nx, ny) < world.distance_to_goal(category, x, y)
            pose = (nx, ny, h, p)
        else:
            pose = (x, y, h + (math.radians(30) if action == TURN_LEFT else -math.radians(30)), p)
    assert action is None and world.distance_to_goal(category, *pose[:2]) < 0.3


def test_turn_towards_picks_the_shorter_way():
    assert turn_towards((0.0, 0.0, 0.0, 0.0), (1.0, 1.0)) == TURN_LEFT
    assert turn_towards((0.0, 0.0, 0.0, 0.0), (1.0, -1.0)) == TURN_RIGHT
    assert turn_towards((0.0, 0.0, 0.0, 0.0), (1.0, 0.1)) is None


def test_oracle_gets_out_of_a_corner_the_grid_passes():
    # Descending the field can press the body into a corner that the 5 cm grid lets through but
    # the exact body does not; the oracle then follows the grid's shortest path for a few steps.
    # The episode comes from the kit's own sampler (tiny preset, house_000, the 45th train
    # episode): its first corner is at step 12, and without the escape the oracle stays there
    # (136 collisions, no success in 150 steps). Found by scanning 900 tiny episodes (150 per
    # train and val scene), of which 6 escape. If the houses or the sampler change so that it no
    # longer meets a corner, this fails instead of passing without testing: rescan (run this
    # loop over `sample_episodes` of each scene, keep those with `escape_steps > 0`) and re-pin.
    episode = sample_episodes(PRESET, ["house_000"], 45, PRESET.seed, prefix="train_")[44]
    assert episode.episode_id == "train_house_000_0044"
    env = ck.ObjectNavEnv(preset=PRESET)
    obs, info = env.reset(options={"episode": episode})
    oracle = ShortestPathOracle()
    oracle.reset(episode, env)
    done, escaped = False, False
    while not done:
        action = oracle.act(obs, info)
        escaped |= oracle.escape_steps > 0  # descend got stuck and the path took over
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    assert escaped, (
        f"{episode.episode_id} no longer meets a corner (houses or sampler changed): rescan the"
        " tiny preset's episodes for one where oracle.escape_steps > 0 and pin it here"
    )
    assert info["success"] and info["collisions"] < 5 and info["steps"] < 60
