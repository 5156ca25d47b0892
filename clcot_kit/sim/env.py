"""The ObjectNav task as a gymnasium environment, registered as `clcot/ObjectNav-v0`."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from clcot_kit.core import layout
from clcot_kit.core.actions import (
    LOOK_DOWN,
    LOOK_UP,
    MOVE_FORWARD,
    N_ACTIONS,
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    check_action,
)
from clcot_kit.core.config import Preset, get_preset, validate
from clcot_kit.core.records import EpisodeRecord, Trajectory
from clcot_kit.sim import metrics
from clcot_kit.sim.camera import Frame, visible_fraction
from clcot_kit.sim.house import scene_ids
from clcot_kit.sim.sensor_noise import SensorNoise
from clcot_kit.sim.world import World, get_world

CATEGORY_SETS = ("all", "seen", "unseen")
OUTCOME_KEYS = (
    "success",
    "spl",
    "soft_spl",
    "distance_to_goal",
    "path_length",
    "collisions",
    "steps",
)


class ObjectNavEnv(gym.Env):
    """Find an object of a given category in a procedural house, from egocentric RGB-D.

    ## Description
    The agent starts at a random pose in a house (clcot_kit.sim.house) and must stop next to any
    instance of the target category (paper §III-A). Episodes are sampled from the scenes of one
    split (`train` or `val`, or an explicit list) or replayed from a record with
    `reset(options={"episode": record})`.

    ## Action Space
    `Discrete(6)` in Habitat's order: 0 stop, 1 move_forward (`agent.forward_step`), 2 turn_left,
    3 turn_right (`agent.turn_angle`), 4 look_up, 5 look_down (`agent.pitch_step`); the defaults
    are Habitat's. Pitch is clamped to ±`agent.max_pitch`. A blocked move advances to contact and
    no further (no sliding, as Habitat's MP3D config) and counts a collision. `step` takes an int
    (or an integer numpy scalar) in 0..5 and refuses anything else (`check_action`): a float such
    as 0.7 would otherwise truncate to stop.

    ## Observation
    `Dict` with `rgb` (H, W, 3) uint8, `depth` (H, W, 1) float32 metres clipped to
    [`camera.min_depth`, `camera.max_depth`],
    `gps` (2,) float32 metres relative to the start pose (forward, right: Habitat's
    EpisodicGPSSensor), `compass` (1,) float32 heading relative to the start in radians
    (counter-clockwise positive, as Habitat's), `objectgoal` (1,) int64
    category id (data/categories.csv). Sensor noise (`preset.noise`, off by default:
    clcot_kit.core.config_sensors) adds grain to `rgb`, relative noise to `depth`, and odometry
    drift to `gps` and `compass`; the world, `info` and the success check stay exact.

    ## Rewards
    As Habitat's ObjectNav: the decrease in geodesic distance to the goal each step, plus
    `slack_reward` per step, plus `success_reward` on success. While either distance is infinite
    (a raw start planted on furniture, `check_start=False`) there is no progress term, so the
    reward stays finite: never inf - inf = NaN, nor an infinite jump when the agent gets out.

    ## Termination
    Terminated when the agent calls stop; truncated after the preset's `task.max_steps` steps
    (the `max_steps` argument overrides it, e.g. for raw demonstration collection).
    Success: stop called, the target visible (its pixels >= `min_visible_fraction` of the frame) and
    the agent's body edge within `success_distance` of an instance's footprint (see
    clcot_kit.sim.world for how this relates to Habitat's view points). `info` carries
    `distance_to_goal`, `success`, `spl`, `soft_spl`, `collisions`, `path_length`, `steps`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(
        self,
        preset: str | Preset | None = None,
        split: str = "train",
        categories: str | tuple[str, ...] = "all",
        scenes: list[str] | None = None,
        render_mode: str | None = None,
        max_steps: int | None = None,
    ) -> None:
        self.preset = validate(preset) if isinstance(preset, Preset) else get_preset(preset)
        self.scene_pool = list(scenes) if scenes is not None else self._split_scenes(split)
        self.allowed_categories = _category_set(categories)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r}; allowed: None, 'rgb_array'")
        self.render_mode = render_mode
        cam, task = self.preset.camera, self.preset.task
        # raw demonstration collection runs past the task's limit, as people did (cleaning caps it)
        self.max_steps = task.max_steps if max_steps is None else int(max_steps)
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps!r}")
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = spaces.Dict(
            {
                "rgb": spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8),
                "depth": spaces.Box(
                    cam.min_depth, cam.max_depth, (cam.height, cam.width, 1), np.float32
                ),
                # houses are tens of metres across; a finite bound keeps env checkers quiet
                "gps": spaces.Box(-1000.0, 1000.0, (2,), np.float32),
                "compass": spaces.Box(-np.pi, np.pi, (1,), np.float32),
                "objectgoal": spaces.Box(0, len(layout.CATEGORIES) - 1, (1,), np.int64),
            }
        )
        self.world: World | None = None
        self.episode: EpisodeRecord | None = None
        noise = self.preset.noise
        self.noise = (
            SensorNoise(noise, self.preset.seed, cam.min_depth, cam.max_depth)
            if noise.enabled
            else None  # exact sensors cost nothing
        )

    def _split_scenes(self, split: str) -> list[str]:
        ids = scene_ids(self.preset.splits)
        if split not in ids:
            raise ValueError(f"unknown split {split!r}; allowed values: {sorted(ids)}")
        return ids[split]

    # ---- gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        episode = options.get("episode")
        if episode is None:
            episode = self._sample_episode()
        elif isinstance(episode, dict):
            episode = EpisodeRecord.from_dict(episode, where="options['episode']")
        elif not isinstance(episode, EpisodeRecord):
            raise ValueError(
                f"options['episode'] must be an EpisodeRecord or a dict, got "
                f"{type(episode).__name__} (load files with clcot_kit.load_episodes)"
            )
        check_start = options.get("check_start", True)
        # check first, then start: a refused episode leaves the running one untouched
        world, start_distance = self._check_episode(episode, check_start=bool(check_start))
        self._start(episode, world, start_distance)
        return self._observation(), self._info()

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if self.over:
            raise RuntimeError(
                "the episode is over (stop was called or steps ran out); call reset()"
            )
        action = check_action(action)  # a float such as 0.7 is refused, not truncated to stop
        before, pose_before = self.distance_to_goal, self.pose
        collided = self._apply(action)
        if self.noise is not None:
            self.noise.step(pose_before, self.pose)
        self.steps += 1
        self.collisions += int(collided)
        # render into the env's own buffer: a steady loop allocates nothing (obs are copies)
        self.frame = self.world.camera.render_into(self.frame, *self.pose)
        self.distance_to_goal = self.world.distance_to_goal(self.target, *self.pose[:2])
        if action == STOP:
            self.called_stop = True
            self.succeeded = self._success_now()
        info = self._info(collided)
        self._record(action, info)
        terminated = self.called_stop
        truncated = not terminated and self.steps >= self.max_steps
        self.over = terminated or truncated
        return self._observation(), self._reward(before), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        from clcot_kit.sim.viz import topdown_array  # matplotlib-free, but only needed here

        path = np.array([p[:2] for p in self.trajectory.poses])
        return topdown_array(
            self.world.scene,
            agent_pose=self.pose,
            path=path,
            shortest_path=self.shortest_path,
            target=self.target,
            agent_radius=self.preset.agent.radius,
        )

    # ---- episode state ----------------------------------------------------------------------
    def _sample_episode(self) -> EpisodeRecord:
        order = self.np_random.permutation(len(self.scene_pool))
        for i in order:
            world = get_world(self.scene_pool[i], self.preset)
            cats = world.reachable_categories(self.allowed_categories)
            if cats:
                category = cats[int(self.np_random.integers(len(cats)))]
                return world.sample_episode(category, self.np_random)
        raise ValueError(
            f"no scene among {self.scene_pool} has a reachable target "
            f"from {self.allowed_categories}"
        )

    def _reward(self, before: float) -> float:
        """Progress (distance before minus after) + slack + the success bonus. No progress term
        while either distance is infinite (an unreachable raw start): inf - inf is NaN."""
        task, after = self.preset.task, self.distance_to_goal
        progress = before - after if math.isfinite(before) and math.isfinite(after) else 0.0
        bonus = task.success_reward if self.succeeded else 0.0
        return float(progress + task.slack_reward + bonus)

    def _check_episode(
        self, episode: EpisodeRecord, check_start: bool = True
    ) -> tuple[World, float]:
        """Raise naming the field when the episode cannot run here; return its world and start
        distance. Changes nothing: `reset` starts the episode only once it passes.

        `check_start=False` (reset option) accepts starts that overlap furniture or cannot reach the
        goal, as raw crowd-sourced episode files contain; such a record stores
        `geodesic_distance = -1` for "unreachable", and its SPL and SoftSPL are 0."""
        if episode.preset != self.preset.name:
            raise ValueError(
                f"episode {episode.episode_id}: field 'preset' is {episode.preset!r} but this env "
                f"runs preset {self.preset.name!r} (houses differ between presets)"
            )
        layout.category_id(episode.object_category)  # raises naming the allowed categories
        # load_scene raises naming the valid ids when the scene does not exist in this preset
        world = get_world(episode.scene_id, self.preset)
        if not world.targets(episode.object_category):
            raise ValueError(
                f"episode {episode.episode_id}: scene {episode.scene_id} has no "
                f"{episode.object_category}; present: {world.scene.categories_present()}"
            )
        x, y = episode.start_position
        d0 = world.distance_to_goal(episode.object_category, x, y)
        if not check_start:
            return world, self._check_unchecked_start(episode, d0)
        if not world.physics.is_free(x, y):
            raise ValueError(
                f"episode {episode.episode_id}: field 'start_position' {episode.start_position} "
                "is inside a wall or an object"
            )
        if not math.isfinite(d0) or d0 <= 0.0:
            raise ValueError(
                f"episode {episode.episode_id}: field 'start_position' {episode.start_position} "
                f"is not on the navigable floor of {episode.scene_id}, cannot reach the target, "
                f"or already stands at it (distance {d0:.3f} m)"
            )
        if abs(d0 - episode.geodesic_distance) > 0.01:
            # the record was made in a different house: same preset name, other contents or seed
            raise ValueError(
                f"episode {episode.episode_id}: field 'geodesic_distance' is "
                f"{episode.geodesic_distance:.3f} m but this house gives {d0:.3f} m; was it "
                "recorded with another preset seed or config?"
            )
        return world, d0

    def _check_unchecked_start(self, episode: EpisodeRecord, d0: float) -> float:
        expected = math.inf if episode.geodesic_distance == -1.0 else episode.geodesic_distance
        same = d0 == expected or abs(d0 - expected) <= 0.01
        if not same:
            raise ValueError(
                f"episode {episode.episode_id}: field 'geodesic_distance' is "
                f"{episode.geodesic_distance:.3f} m but this house gives {d0:.3f} m (-1 stands for "
                "an unreachable start)"
            )
        return d0

    def _start(self, episode: EpisodeRecord, world: World, start_distance: float) -> None:
        self.world, self.episode = world, episode
        self.target = episode.object_category
        x, y = episode.start_position
        self.pose = (float(x), float(y), float(episode.start_heading), 0.0)
        self.steps = self.collisions = 0
        self.path_length = 0.0
        self.called_stop = self.succeeded = self.over = False
        self.frame: Frame = self.world.camera.render(*self.pose)  # the buffer steps render into
        self.distance_to_goal = self.start_distance = start_distance
        self._shortest_path = None  # computed on first use: it costs more than a reset
        self.trajectory = Trajectory(episode=episode, poses=[self.pose])
        self.trajectory.distances.append(self.distance_to_goal)
        if self.noise is not None:
            self.noise.reset(episode.episode_id, self.pose)

    @property
    def shortest_path(self) -> np.ndarray:
        """(N, 2) world points of the shortest path from the episode's start to the goal."""
        if self._shortest_path is None:
            x, y = self.episode.start_position
            field_ = self.world.goal_field(self.target)
            self._shortest_path = self.world.navgrid.shortest_path(field_, x, y)
        return self._shortest_path

    def _apply(self, action: int) -> bool:
        """Change the pose by one action; return whether a move was blocked."""
        x, y, heading, pitch = self.pose
        agent = self.preset.agent
        turn, tilt = math.radians(agent.turn_angle), math.radians(agent.pitch_step)
        collided = False
        if action == MOVE_FORWARD:
            nx, ny, collided = self.world.physics.move(x, y, heading, agent.forward_step)
            self.path_length += math.hypot(nx - x, ny - y)
            x, y = nx, ny
        elif action in (TURN_LEFT, TURN_RIGHT):
            heading = _wrap(heading + (turn if action == TURN_LEFT else -turn))
        elif action in (LOOK_UP, LOOK_DOWN):
            limit = math.radians(agent.max_pitch)
            pitch = float(np.clip(pitch + (tilt if action == LOOK_UP else -tilt), -limit, limit))
        self.pose = (x, y, heading, pitch)
        return collided

    def would_succeed(self) -> bool:
        """Whether calling stop now would succeed (the demonstrations record it at every pose)."""
        return self._success_now()

    def _success_now(self) -> bool:
        """Near *and* visible for the same instance: being near one bed through a wall while seeing
        another across the room is not a success."""
        task, radius = self.preset.task, self.preset.agent.radius
        x, y = self.pose[:2]
        for box in self.world.targets(self.target):
            seen = visible_fraction(self.frame, [box.box_id + 1]) >= task.min_visible_fraction
            # clamped: the body may stand under an object mounted above it (a picture, a towel)
            edge = max(box.distance_to(x, y) - radius, 0.0)
            if metrics.success(True, edge, seen, task.success_distance):
                return True
        return False

    def _record(self, action: int, info: dict) -> None:
        self.trajectory.actions.append(action)
        self.trajectory.poses.append(self.pose)
        self.trajectory.distances.append(self.distance_to_goal)
        self.trajectory.outcome = {k: info[k] for k in OUTCOME_KEYS}

    # ---- observation and info ---------------------------------------------------------------
    def _observation(self) -> dict:
        # with odometry noise, gps and compass report the believed pose, not the true one
        x, y, heading = self.pose[:3] if self.noise is None else self.noise.believed
        x0, y0 = self.episode.start_position
        h0 = self.episode.start_heading
        dx, dy = x - x0, y - y0
        # Habitat's EpisodicGPSSensor is in the start frame, [-z, x] in its axes: (forward, right).
        forward = dx * math.cos(h0) + dy * math.sin(h0)
        right = dx * math.sin(h0) - dy * math.cos(h0)
        obs = {
            "rgb": self.frame.rgb.copy(),
            "depth": self.frame.depth[..., None].copy(),
            "gps": np.array([forward, right], np.float32),
            "compass": np.array([_wrap(heading - h0)], np.float32),
            "objectgoal": np.array([layout.category_id(self.target)], np.int64),
        }
        return obs if self.noise is None else self.noise.apply(obs)

    def _info(self, collided: bool = False) -> dict:
        d0, dT, L = self.start_distance, self.distance_to_goal, self.path_length
        reachable = math.isfinite(d0) and math.isfinite(dT)  # False only for unchecked raw starts
        return {
            "distance_to_goal": dT,
            "success": self.succeeded,
            "spl": metrics.spl(self.succeeded, d0, L) if reachable else 0.0,
            "soft_spl": metrics.soft_spl(d0, dT, L) if reachable else 0.0,
            "collisions": self.collisions,
            "collided": collided,
            "path_length": L,
            "steps": self.steps,
            "episode_id": self.episode.episode_id,
            "object_category": self.target,
        }


def _wrap(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _category_set(categories: str | tuple[str, ...]) -> tuple[str, ...]:
    if isinstance(categories, str):
        sets = {
            "all": tuple(layout.CATEGORIES),
            "seen": layout.SEEN_CATEGORIES,
            "unseen": layout.UNSEEN_CATEGORIES,
        }
        if categories not in sets:
            raise ValueError(f"categories {categories!r}; allowed: {CATEGORY_SETS} or a tuple")
        return sets[categories]
    for c in categories:
        layout.category_id(c)
    return tuple(categories)
