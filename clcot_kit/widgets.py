"""Interactive pictures for notebooks: an episode player and a teleop panel (ipywidgets).

Both draw one composite picture per step — the RGB frame, the depth frame and the top-down map with
the path so far — and push it into an `ipywidgets.Image` as PNG bytes. `frame_at(i)` / `picture()`
return the same picture as an array, so the logic is testable without a browser.

Keys in the teleop panel (type them into its key box): w forward, a left, d right, r look up,
f look down, x stop.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from clcot_kit.camera import Frame
from clcot_kit.config import Preset, get_preset
from clcot_kit.env import ACTION_NAMES, ObjectNavEnv
from clcot_kit.episodes import Trajectory
from clcot_kit.viz import topdown_array
from clcot_kit.world import get_world

KEYS = {"x": 0, "w": 1, "a": 2, "d": 3, "r": 4, "f": 5}


def composite(frame: Frame, world_map: np.ndarray, max_depth: float = 5.0) -> np.ndarray:
    """RGB | depth (grey, near = bright) | map, side by side at the frame's height: (H, W', 3)."""
    h = frame.rgb.shape[0]
    depth = (255 * (1.0 - np.clip(frame.depth / max_depth, 0, 1))).astype(np.uint8)
    depth_rgb = np.repeat(depth[..., None], 3, axis=2)
    scale = h / world_map.shape[0]
    rows = np.minimum((np.arange(h) / scale).astype(int), world_map.shape[0] - 1)
    width = max(1, int(world_map.shape[1] * scale))
    cols = np.minimum((np.arange(width) / scale).astype(int), world_map.shape[1] - 1)
    small_map = world_map[rows][:, cols]  # nearest-neighbour resize, no extra dependency
    gap = np.full((h, 4, 3), 255, np.uint8)
    return np.concatenate([frame.rgb, gap, depth_rgb, gap, small_map], axis=1)


def step_picture(world, frame: Frame, poses, shortest_path, target: str) -> np.ndarray:
    """The composite picture of one step: the frame, and the map with the path up to `poses[-1]`."""
    world_map = topdown_array(
        world.scene,
        agent_pose=poses[-1],
        path=np.array([p[:2] for p in poses]),
        shortest_path=shortest_path,
        target=target,
        agent_radius=world.preset.agent.radius,
    )
    return composite(frame, world_map, world.preset.camera.max_depth)


def png_bytes(image: np.ndarray) -> bytes:
    import matplotlib.image

    buf = io.BytesIO()
    matplotlib.image.imsave(buf, image, format="png")
    return buf.getvalue()


class EpisodePlayer:
    """Step through a recorded trajectory with a slider and a play button."""

    def __init__(self, trajectory: Trajectory | str | Path, preset: Preset | None = None) -> None:
        if not isinstance(trajectory, Trajectory):
            trajectory = Trajectory.load(trajectory)
        self.trajectory = trajectory
        self.preset = preset or get_preset(trajectory.episode.preset)
        self.world = get_world(trajectory.episode.scene_id, self.preset)
        field_ = self.world.goal_field(trajectory.episode.object_category)
        x, y = trajectory.episode.start_position
        self.shortest = self.world.navgrid.shortest_path(field_, x, y)
        self._widget = None

    def __len__(self) -> int:
        return len(self.trajectory.poses)

    def frame_at(self, i: int) -> np.ndarray:
        """The composite picture after `i` actions."""
        poses = self.trajectory.poses
        if not 0 <= i < len(poses):
            raise ValueError(
                f"step {i} is out of range; this trajectory has steps 0-{len(poses) - 1}"
            )
        frame = self.world.camera.render(*poses[i])
        target = self.trajectory.episode.object_category
        return step_picture(self.world, frame, poses[: i + 1], self.shortest, target)

    def caption(self, i: int) -> str:
        t = self.trajectory
        action = ACTION_NAMES[t.actions[i - 1]] if i > 0 else "start"
        dist = t.distances[i] if i < len(t.distances) else float("nan")
        return (
            f"<b>{t.episode.episode_id}</b> · find <b>{t.episode.object_category}</b> · "
            f"step {i}/{len(t.actions)} · last action: {action} · distance to goal {dist:.2f} m"
        )

    def widget(self):
        import ipywidgets as w

        image = w.Image(format="png", value=png_bytes(self.frame_at(0)))
        label = w.HTML(self.caption(0))
        slider = w.IntSlider(0, 0, len(self) - 1, description="step")
        play = w.Play(value=0, min=0, max=len(self) - 1, interval=150)
        w.jslink((play, "value"), (slider, "value"))

        def show(change):
            image.value = png_bytes(self.frame_at(change["new"]))
            label.value = self.caption(change["new"])

        slider.observe(show, names="value")
        return w.VBox([w.HBox([play, slider]), label, image])

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget())


class Teleop:
    """Drive the agent yourself with buttons (or keys in the key box); save it as a trajectory."""

    def __init__(self, env: ObjectNavEnv, seed: int | None = None, episode=None) -> None:
        self.env = env.unwrapped
        options = {"episode": episode} if episode is not None else None
        self.obs, self.info = self.env.reset(seed=seed, options=options)
        self.done = False

    def press(self, action: int) -> dict:
        """Take one action (ignored once the episode has ended); returns the step's info."""
        if not self.done:
            self.obs, _, terminated, truncated, self.info = self.env.step(action)
            self.done = terminated or truncated
        return self.info

    def picture(self) -> np.ndarray:
        env = self.env
        return step_picture(
            env.world, env.frame, env.trajectory.poses, env.shortest_path, env.target
        )

    def status(self) -> str:
        i = self.info
        end = " · <b>episode over</b>" if self.done else ""
        return (
            f"find <b>{self.env.target}</b> · step {i['steps']}"
            f" · distance {i['distance_to_goal']:.2f} m"
            f" · collisions {i['collisions']} · success {i['success']}{end}"
        )

    def save(self, path: str | Path) -> Path:
        trajectory = self.env.trajectory
        trajectory.agent = "teleop"
        return trajectory.save(path)

    def widget(self, save_path: str | Path = "runs/teleop/episode.json"):
        import ipywidgets as w

        image = w.Image(format="png", value=png_bytes(self.picture()))
        label = w.HTML(self.status())

        def act(action):
            self.press(action)
            image.value = png_bytes(self.picture())
            label.value = self.status()

        buttons = []
        for action, name in enumerate(ACTION_NAMES):
            button = w.Button(description=name)
            button.on_click(lambda _b, a=action: act(a))
            buttons.append(button)
        keys = w.Text(placeholder="keys: w a d r f x", description="keys")

        def on_key(change):
            for ch in change["new"]:
                if ch in KEYS:
                    act(KEYS[ch])
            keys.value = ""

        keys.observe(on_key, names="value")
        save = w.Button(description="save episode", button_style="success")
        save.on_click(lambda _b: setattr(label, "value", f"saved to {self.save(save_path)}"))
        return w.VBox([w.HBox(buttons), w.HBox([keys, save]), label, image])

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget())
