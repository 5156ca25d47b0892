"""A reactive demonstrator: its reason for each action is in what a policy sees (issue 12, §0).

Why: the human-like searcher acts on a memory it never shows (its map, the frontier it chose,
its look-around), so its action cannot be learned from the frame and the last actions (issue 12,
§0 measured it: 0 SR in closed loop for every input set). This demonstrator keeps no map. Each
action is a function of the current frame, whether its last step was blocked, the last few
actions it made, and a coin it tosses when it is blocked:

- **target in view** (its pixels, from the renderer's instance map, cover `notice_fraction` of
  the frame; the same stand-in for a person's recognition the searcher uses): turn until it is
  within `centre_band` of the middle, then walk at it; once its depth is under `stop_depth` walk
  on until the step is blocked (a blocked step ends at contact, inside the success radius) and
  stop there, tilting down first if too little of it is in view for a success to count;
- **blocked on the way to it** (an obstacle nearer than `approach_clearance` in the band the body
  sweeps, read from depth as the pixels between the floor and `obstacle_top`; or the last
  forward step did not move): turn left or right at random, then take 1-`detour_steps` forward
  steps round the blocker;
- **otherwise** explore: blocked (nearer than `clearance`), keep turning the way it last turned,
  else towards the freer half of the view; if an image column sees free floor `open_ratio` times
  farther than ahead, off the middle by more than `open_offset`, and it did not just turn, turn
  that way (a doorway, a corridor); else walk forward. A tilted camera is levelled first.

The coin breaks the cycles a map-less agent falls into (left, right, left...). The demonstrator
reads the env for the instance map only, as the searcher does; everything else comes from the
observation (`depth`, `gps`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from clcot_kit.core.actions import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.sim.perception import pixel_height

TURNS = (TURN_LEFT, TURN_RIGHT)


@dataclass(frozen=True)
class ReactiveConfig:
    """The reactive demonstrator's habits (distances in metres, shares of the frame)."""

    notice_fraction: float = 0.002
    """Smallest share of the frame the target must cover to be acted on (the searcher's)."""
    centre_band: float = 0.2
    """Target centre this far (share of the width) off the middle makes it turn. Over half the
    0.38-width shift of one 30° turn at 79° HFoV, so it does not turn back and forth."""
    stop_depth: float = 0.6
    """Target nearer than this: walk on to contact, then stop (depth reads 0.5 m at its
    minimum, so contact is the only sign of being closer)."""
    visible_to_stop: float = 0.005
    """Share of the frame the target must cover at the stop (the task's min_visible_fraction)."""
    clearance: float = 0.6
    """Exploring, an obstacle nearer than this ahead makes it turn."""
    approach_clearance: float = 0.55
    """Walking at the target, an obstacle (not the target) nearer than this ahead is a blocker."""
    body_half_width: float = 0.24
    """Half the band the body sweeps: its radius (0.18 m) and a margin."""
    obstacle_top: float = 1.2
    """Pixels between the floor and this height are obstacles (the body is 0.88 m tall)."""
    detour_steps: int = 3
    """At most this many forward steps round a blocker after its turn."""
    open_ratio: float = 2.0
    """A column this many times freer than ahead draws it towards it."""
    open_offset: float = 0.25
    """...when it is this far (share of the width) off the middle."""
    seed: int = 0
    """With the episode id, seeds the coin."""


class ReactiveDemonstrator:
    """`reset(episode, env)` / `act(obs, info)`, like the searcher; see the module doc."""

    name = "reactive"

    def __init__(self, config: ReactiveConfig | None = None) -> None:
        self.cfg = config or ReactiveConfig()

    def config_dict(self) -> dict:
        """Its settings, as a demonstration records them (`demos.rollout.run_demo`)."""
        return asdict(self.cfg)

    def reset(self, episode: EpisodeRecord, env) -> None:
        """Start an episode: the env is kept for its instance map and camera geometry."""
        self.env, preset = env, env.preset
        boxes = env.world.scene.boxes
        self.targets = np.array(
            [b.box_id + 1 for b in boxes if b.category == episode.object_category]
        )
        self.rng = np.random.default_rng([self.cfg.seed, *episode.episode_id.encode()])
        self.actions: list[int] = []
        self.detour: deque[int] = deque()
        self.gps: tuple | None = None
        self.bumped, self.pitch = False, 0
        width = preset.camera.width
        focal = 0.5 * width / math.tan(0.5 * math.radians(preset.camera.hfov))
        self.column_slope = np.abs(np.arange(width) + 0.5 - 0.5 * width) / focal  # (W,)

    def act(self, obs: dict, info: dict | None = None) -> int:
        gps = tuple(np.round(obs["gps"], 4))
        self.bumped = bool(self.actions) and self.actions[-1] == MOVE_FORWARD and gps == self.gps
        self.gps = gps
        depth = obs["depth"][..., 0]
        if self.detour and self._ahead(depth) > self.cfg.approach_clearance and not self.bumped:
            action = self.detour.popleft()
        else:
            self.detour.clear()
            action = self._decide(depth)
        self.actions.append(action)
        self.pitch += {LOOK_UP: 1, LOOK_DOWN: -1}.get(action, 0)
        return action

    def took(self, action: int) -> None:
        """Shadowing another agent (DAgger): `action`, taken instead of the one `act` just
        proposed, becomes its last action, so its next decision (was the step blocked, which way
        it last turned, how far it is tilted) follows what the env really did. A detour it had
        planned is dropped when the taken action leaves it."""
        proposed = self.actions[-1]
        if action == proposed:
            return
        tilt = {LOOK_UP: 1, LOOK_DOWN: -1}
        self.actions[-1] = action
        agent = self.env.preset.agent
        limit = round(agent.max_pitch / agent.pitch_step)  # the env clamps the camera's tilt
        self.pitch = int(np.clip(self.pitch + tilt.get(action, 0) - tilt.get(proposed, 0),
                                 -limit, limit))  # fmt: skip
        self.detour.clear()

    # ---- the decision --------------------------------------------------------------------------
    def _decide(self, depth: np.ndarray) -> int:
        mask = np.isin(self.env.frame.instance, self.targets)
        if mask.mean() >= self.cfg.notice_fraction:
            return self._to_target(mask, depth)
        if self.pitch:
            return LOOK_DOWN if self.pitch > 0 else LOOK_UP
        return self._explore(depth)

    def _to_target(self, mask: np.ndarray, depth: np.ndarray) -> int:
        cfg = self.cfg
        rows, cols = np.nonzero(mask)
        off = cols.mean() / mask.shape[1] - 0.5
        if abs(off) > cfg.centre_band:
            return TURN_LEFT if off < 0 else TURN_RIGHT
        near = float(np.percentile(depth[mask], 5))
        if near <= cfg.stop_depth:
            if not self.bumped:
                return MOVE_FORWARD  # close the last gap: a blocked step ends at contact
            return STOP if mask.mean() >= cfg.visible_to_stop else LOOK_DOWN
        if rows.max() >= mask.shape[0] - 2 and self.pitch > -1 and near < 1.2:
            return LOOK_DOWN  # it is leaving the frame at the bottom: keep it in view
        if self._ahead(depth) > cfg.approach_clearance and not self.bumped:
            return MOVE_FORWARD
        return self._go_round()

    def _explore(self, depth: np.ndarray) -> int:
        cfg = self.cfg
        ahead = self._ahead(depth)
        free = self._free(depth)
        if ahead < cfg.clearance or self.bumped:
            return self._turn_away(free)
        best = int(np.argmax(free))
        off = best / len(free) - 0.5
        turned = any(a in TURNS for a in self.actions[-4:])
        if free[best] > cfg.open_ratio * ahead and abs(off) > cfg.open_offset and not turned:
            return TURN_LEFT if off < 0 else TURN_RIGHT
        return MOVE_FORWARD

    def _turn_away(self, free: np.ndarray) -> int:
        """Exploring and blocked: keep turning the way it last turned (a wall is passed in one
        sweep), else towards the freer half of the view."""
        turns = [a for a in self.actions[-4:] if a in TURNS]
        if turns:
            return turns[-1]
        half = len(free) // 2
        return TURN_LEFT if free[:half].mean() >= free[half:].mean() else TURN_RIGHT

    def _go_round(self) -> int:
        """A turn either way at random, then a few forward steps past the blocker."""
        self.detour.extend([MOVE_FORWARD] * int(self.rng.integers(1, self.cfg.detour_steps + 1)))
        return TURN_LEFT if self.rng.random() < 0.5 else TURN_RIGHT

    # ---- free space from depth -----------------------------------------------------------------
    def _free(self, depth: np.ndarray) -> np.ndarray:
        """(W,) depth of the nearest obstacle pixel per column (max depth when none): floor and
        what is above the body are not obstacles."""
        preset = self.env.preset
        height = pixel_height(depth, self.pitch * math.radians(preset.agent.pitch_step), preset)
        obstacle = (height > 0.05) & (height < self.cfg.obstacle_top)
        return np.where(obstacle, depth, preset.camera.max_depth).min(axis=0)

    def _ahead(self, depth: np.ndarray) -> float:
        """Free distance in the band the body sweeps."""
        free = self._free(depth)
        body = self.column_slope * free < self.cfg.body_half_width
        return float(free[body].min()) if body.any() else float(free.max())
