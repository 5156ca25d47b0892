"""The human-like searcher and its own map: it never reads the goal, it searches, it is seeded."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.core.config_demos import SearcherConfig
from clcot_kit.demos.egomap import EgoMap
from clcot_kit.demos.frontier_choice import target_probability
from clcot_kit.demos.oracle import ShortestPathOracle
from clcot_kit.demos.searcher import HumanLikeSearcher, Mode
from clcot_kit.sim.env import LOOK_DOWN, LOOK_UP, TURN_LEFT, TURN_RIGHT
from clcot_kit.sim.gridgeom import segments_cross_boxes
from clcot_kit.sim.world import sample_episodes

PRESET = ck.get_preset("tiny")


@pytest.fixture(scope="module")
def episodes():
    return sample_episodes(PRESET, ck.scene_ids(PRESET.splits)["val"], 3, 0, prefix="t_")


class _SeenBoxes:
    """`scene.boxes` that only answers for objects that have been in a frame so far."""

    def __init__(self, boxes, seen_ids):
        self._boxes, self._seen = boxes, seen_ids

    def __getitem__(self, i):
        if i + 1 not in self._seen:
            raise AssertionError(f"the searcher looked up box {i}, which it has never seen")
        return self._boxes[i]


class _BlindScene:
    """The house as the searcher may know it: its rooms (their look), its height, and only the
    objects it has seen. No target positions, no category lists: those raise AttributeError."""

    def __init__(self, scene, seen_ids):
        self.rooms, self.wall_height, self.width, self.depth = (
            scene.rooms, scene.wall_height, scene.width, scene.depth,
        )  # fmt: skip
        self.boxes = _SeenBoxes(scene.boxes, seen_ids)


class _BlindWorld:
    """What the searcher may use of a world: the blind scene, the grid, the physics. No goal
    fields, no distances to the goal: touching them raises AttributeError."""

    def __init__(self, world, seen_ids):
        self.scene = _BlindScene(world.scene, seen_ids)
        self.navgrid, self.physics = world.navgrid, world.physics


class _BlindEnv:
    def __init__(self, env):
        self._env = env
        self.preset = env.preset
        self.seen_ids: set[int] = set()
        self.world = _BlindWorld(env.world, self.seen_ids)

    @property
    def frame(self):
        frame = self._env.frame
        self.seen_ids.update(int(i) for i in np.unique(frame.instance))
        return frame

    pose = property(lambda self: self._env.pose)


def _run(env, agent, episode, blind=False):
    obs, info = env.reset(options={"episode": episode})
    agent.reset(episode, _BlindEnv(env) if blind else env)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        done = terminated or truncated
    return env.trajectory


def test_searcher_never_reads_the_goal(episodes):
    env = ck.ObjectNavEnv(preset=PRESET, max_steps=200)
    searcher = HumanLikeSearcher(seed=0)
    free = [_run(env, searcher, ep).actions for ep in episodes[:3]]
    blind = [_run(env, searcher, ep, blind=True).actions for ep in episodes[:3]]
    assert blind == free  # the same decisions with the goal made unreadable


def test_searcher_searches_rather_than_beelines(episodes):
    env = ck.ObjectNavEnv(preset=PRESET, max_steps=500)
    human, oracle = HumanLikeSearcher(seed=0), ShortestPathOracle()
    h = [_run(env, human, ep).outcome for ep in episodes]
    o = [_run(env, oracle, ep).outcome for ep in episodes]
    assert np.mean([r["success"] for r in h]) >= 0.6
    assert all(r["success"] for r in o)
    assert np.mean([r["spl"] for r in h]) < np.mean([r["spl"] for r in o])
    assert np.mean([r["steps"] for r in h]) > 1.5 * np.mean([r["steps"] for r in o])


def test_opening_look_around_and_seeding(episodes):
    env = ck.ObjectNavEnv(preset=PRESET, max_steps=200)
    always = HumanLikeSearcher(SearcherConfig(look_around_probability=1.0), seed=0)
    actions = _run(env, always, episodes[0]).actions
    assert actions[:12] == [TURN_LEFT] * 12
    runs = {
        seed: [_run(env, HumanLikeSearcher(seed=seed), ep).actions for ep in episodes[:3]]
        for seed in (0, 1)
    }
    again = [_run(env, HumanLikeSearcher(seed=0), ep).actions for ep in episodes[:3]]
    assert again == runs[0] and runs[1] != runs[0]


def test_egomap_sees_nothing_through_walls():
    env = ck.ObjectNavEnv(preset=PRESET, split="val")
    env.reset(seed=3)
    world = env.world
    m = EgoMap(world.scene, world.navgrid, 0.88, PRESET.camera.hfov, PRESET.camera.width)
    for _ in range(12):  # a full turn in place
        m.update(env.frame, env.pose)
        env.step(TURN_LEFT)
    rows, cols = np.nonzero(m.seen)
    xs, ys = world.navgrid.cell_to_world(rows, cols)
    x, y = env.pose[:2]
    ends = np.stack([xs, ys], axis=1)
    start = np.array([x, y])
    direction = ends - start
    length = np.linalg.norm(direction, axis=1, keepdims=True)
    # pull each seen cell back by 15 cm: a hit cell (and, at a grazing angle, its centre) may lie
    # in the wall's face; a leak into the next room would lie beyond the 10 cm wall
    back = np.clip(1 - 0.15 / np.maximum(length, 1e-9), 0, 1)
    pulled = start + direction * back
    # walls shrunk by half a cell diagonal: a ray passing a door jamb by a centimetre marks cells
    # whose centres lie just across the jamb's corner; a leak through a wall crosses its core
    shrink = 0.75 * world.navgrid.cell
    walls = np.array(
        [
            [b.x0 + shrink, b.y0 + shrink, b.x1 - shrink, b.y1 - shrink]
            for b in world.scene.boxes
            if b.kind == "wall"
        ]
    )
    crossing = segments_cross_boxes(np.repeat(start[None], len(ends), 0), pulled, walls)
    assert m.seen.sum() > 500 and not crossing.any()
    assert float(length.max()) <= PRESET.camera.max_depth + 0.2
    assert m.rooms_seen and world.scene.room_at(x, y) in m.rooms_seen


def test_frontiers_are_seen_walkable_cells_next_to_unseen():
    env = ck.ObjectNavEnv(preset=PRESET, split="val")
    env.reset(seed=5)
    world = env.world
    m = EgoMap(world.scene, world.navgrid, 0.88, PRESET.camera.hfov, PRESET.camera.width)
    m.update(env.frame, env.pose)
    frontiers = m.frontiers()
    assert frontiers
    walk = m.walkable()
    for f in frontiers:
        r, c = f.cells.T
        assert walk[r, c].all()
        for i, j in f.cells:
            assert (~m.seen[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2]).any()


def test_config_is_recorded_and_changes_behaviour(episodes):
    env = ck.ObjectNavEnv(preset=PRESET, max_steps=200)
    lazy = HumanLikeSearcher(replace(SearcherConfig(), look_around_probability=0.0), seed=0)
    assert lazy.config_dict()["look_around_probability"] == 0.0
    actions = _run(env, lazy, episodes[0]).actions
    assert actions[:12] != [TURN_LEFT] * 12


def _quiet(**fields):
    """A searcher config that never notices the target, so its own habits show alone."""
    return SearcherConfig(look_around_probability=0.0, notice_probability=0.0,
                          recall_after=10_000, **fields)  # fmt: skip


@pytest.mark.parametrize(
    ("aside", "pair"), [(1.0, [TURN_RIGHT, TURN_LEFT]), (0.0, [LOOK_DOWN, LOOK_UP])]
)
def test_a_slow_searcher_hesitates_at_the_configured_rate(episodes, aside, pair):
    env = ck.ObjectNavEnv(preset=PRESET, max_steps=20)
    cfg = _quiet(slow_rate=1.0, slow_hesitation_rate=1.0, glance_aside_share=aside)
    actions = _run(env, HumanLikeSearcher(cfg, seed=0), episodes[0]).actions
    assert actions == pair * 10  # every exploring step is a hesitation, a glance aside or down


def test_wandering_turns_at_most_wander_max_turns(episodes):
    env = ck.ObjectNavEnv(preset=PRESET, max_steps=60)
    straight = _quiet(hesitation_rate=0.0, slow_rate=0.0, wander_rate=1.0, wander_max_turns=0)
    assert set(_run(env, HumanLikeSearcher(straight, seed=0), episodes[0]).actions) == {1}
    drift = replace(straight, wander_max_turns=2)
    actions = _run(env, HumanLikeSearcher(drift, seed=0), episodes[0]).actions
    runs = "".join("t" if a in (TURN_LEFT, TURN_RIGHT) else "f" for a in actions).split("f")
    assert max(len(r) for r in runs) == 2 and actions.count(1) == 60 - sum(map(len, runs))


def test_modes_keep_one_meaning_per_field(episodes):
    env = ck.ObjectNavEnv(preset=PRESET, max_steps=200)
    started = 0
    for episode in episodes:
        searcher = HumanLikeSearcher(SearcherConfig(room_look_probability=1.0), seed=0)
        obs, info = env.reset(options={"episode": episode})
        searcher.reset(episode, env)
        assert searcher.mode is Mode.EXPLORE
        done, before = False, Mode.EXPLORE
        while not done:
            action = searcher.act(obs, info)
            mode = searcher.mode
            assert (searcher.target_instance is not None) == (mode is Mode.APPROACH)
            if mode is not Mode.APPROACH:  # a room check may wait under an approach
                assert (searcher.room_check is not None) == (mode is Mode.CHECK_ROOM)
            started += mode is Mode.CHECK_ROOM and before is not Mode.CHECK_ROOM
            before = mode
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        if info["success"]:  # it stops beside what it approached, and that is the target
            box = env.world.scene.boxes[searcher.target_instance - 1]
            assert mode is Mode.APPROACH and box.category == episode.object_category
    assert started >= 1  # entering a second room starts a room check at probability 1


def test_reaching_a_frontier_strikes_off_a_square_of_visited_half_size(episodes):
    env = ck.ObjectNavEnv(preset=PRESET)
    env.reset(options={"episode": episodes[0]})
    grid = env.world.navgrid
    for half in (0.3, 0.6):
        searcher = HumanLikeSearcher(SearcherConfig(visited_half_size=half), seed=0)
        searcher.reset(episodes[0], env)
        searcher.frontiers.mark_visited()
        rows, cols = np.nonzero(searcher.frontiers.visited)
        xs, ys = grid.cell_to_world(rows, cols)
        x, y = env.pose[:2]
        assert np.abs(xs - x).max() < half and np.abs(ys - y).max() < half
        side = 2 * half / grid.cell
        assert (side - 2) ** 2 <= rows.size <= (side + 1) ** 2


def test_searcher_config_refuses_values_out_of_range():
    with pytest.raises(ValueError, match=r"SearcherConfig.detour_rate = 1.5 .*in \[0, 1\]"):
        SearcherConfig(detour_rate=1.5)
    with pytest.raises(ValueError, match="SearcherConfig.wander_max_turns = -1"):
        SearcherConfig(wander_max_turns=-1)
    with pytest.raises(ValueError, match="SearcherConfig.approach_margin = nan"):
        SearcherConfig(approach_margin=float("nan"))
    with pytest.raises(ValueError, match="SearcherConfig.replan_every = 0 must be >= 1"):
        SearcherConfig(replan_every=0)


def test_flat_prior_gives_every_room_the_same_value(episodes):
    with pytest.raises(ValueError, match=r"SearcherConfig.prior = 'none' .*layout \| flat"):
        SearcherConfig(prior="none")
    env = ck.ObjectNavEnv(preset=PRESET, split="val")
    values = {}
    for prior in ("layout", "flat"):
        env.reset(options={"episode": episodes[0]})
        searcher = HumanLikeSearcher(replace(PRESET.searcher, prior=prior))
        searcher.reset(episodes[0], env)
        searcher.map.rooms_seen.update(r.room_id for r in env.world.scene.rooms)  # all glimpsed
        values[prior] = [searcher.frontiers.room_value(r.room_id) for r in env.world.scene.rooms]
    assert len(set(values["flat"])) == 1
    assert len(set(values["layout"])) > 1  # the target is likelier in some rooms than others
    assert values["flat"][0] == target_probability(None, episodes[0].object_category)


def test_a_pending_target_in_view_is_not_noticed_again(episodes):
    """A target seen with no seen way to it waits in `pending` (retried every replan_every
    steps); noticing it anew each frame made the searcher alternate between an abandoned approach
    and its room check, turning left and right in place until the step limit (issue 11)."""
    env = ck.ObjectNavEnv(preset=PRESET)
    env.reset(options={"episode": episodes[0]})
    ids = [int(i) for i in np.unique(env.frame.instance) if i > 0]
    assert ids, "the start frame shows an object"
    cfg = SearcherConfig(notice_probability=1.0, notice_distance=100.0, notice_fraction=0.0)
    searcher = HumanLikeSearcher(cfg, seed=0)
    searcher.reset(episodes[0], env)
    searcher.target = env.world.scene.boxes[ids[0] - 1].category  # something in view
    searcher._notice()
    assert searcher.mode is Mode.APPROACH  # a sure noticer walks to what it sees
    searcher.reset(episodes[0], env)
    searcher.target = env.world.scene.boxes[ids[0] - 1].category
    searcher.pending = {i for i in ids if env.world.scene.boxes[i - 1].category == searcher.target}
    searcher._notice()
    assert searcher.mode is Mode.EXPLORE and searcher.target_instance is None
