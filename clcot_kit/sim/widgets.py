"""Interactive pictures for notebooks: an episode player and a teleop panel (ipywidgets).

Both draw one composite picture per step — the RGB frame, the depth frame and the top-down map with
the path so far — and push it into an `ipywidgets.Image` as PNG bytes. `frame_at(i)` / `picture()`
return the same picture as an array, so the logic is testable without a browser. Under the picture
a legend gives the colour of every object category in the house. `EpisodePlayer.filmstrip` draws
the same steps as a static matplotlib figure, with column titles, a depth scale and the legend.

Keys in the teleop panel (type them into its key box): `KEYS`, listed by `key_map()` and on the
panel's buttons: w move_forward, a turn_left, d turn_right, r look_up, f look_down, x stop.
"""

from __future__ import annotations

import html
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from clcot_kit.core.actions import ACTION_NAMES
from clcot_kit.core.config import Preset, get_preset
from clcot_kit.core.records import Trajectory
from clcot_kit.sim.camera import Frame
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.sim.raster import object_swatches
from clcot_kit.sim.scene import Scene
from clcot_kit.sim.viz import topdown_array
from clcot_kit.sim.world import get_world

KEYS = {"x": 0, "w": 1, "a": 2, "d": 3, "r": 4, "f": 5}
"""Teleop keys: w a d move and turn like a game's WASD, r / f raise and lower the gaze, x stops."""
_KEY_OF = {action: key for key, action in KEYS.items()}
FILMSTRIP_COLUMNS = (
    "RGB (what the agent sees)",
    "depth",
    "map: path so far (blue), shortest (green)",
)


def key_map() -> list[tuple[str, int, str]]:
    """(key, action id, action name) for every teleop key, in action order."""
    return [(_KEY_OF[a], a, name) for a, name in enumerate(ACTION_NAMES)]


def legend_html(scene: Scene) -> str:
    """The object colours of a house as a line of HTML swatches (the widgets' map legend)."""
    items = [
        f'<span style="display:inline-block;width:11px;height:11px;background:rgb{color};'
        f'border:1px solid #555;margin:0 3px 0 9px"></span>{html.escape(name)}'
        for name, color in object_swatches(scene)
    ]
    return '<div style="font-size:11px;line-height:1.6">objects: ' + "".join(items) + "</div>"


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
        self._check_step(i)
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
        legend = w.HTML(legend_html(self.world.scene))
        return w.VBox([w.HBox([play, slider]), label, image, legend])

    def filmstrip(self, steps: int | Sequence[int] = 6):
        """A static figure of the walk: one row per step (`steps` evenly spaced ones, or those
        given), columns RGB | depth | map with the path so far; needs no live kernel."""
        import matplotlib.pyplot as plt

        from clcot_kit.sim import viz

        if isinstance(steps, int):
            steps = np.linspace(0, len(self) - 1, max(1, steps)).astype(int).tolist()
        for i in steps:
            self._check_step(i)
        scene, cam = self.world.scene, self.preset.camera
        ratio = (scene.width / scene.depth) / (cam.width / cam.height)  # map beside square frames
        fig, axes = plt.subplots(
            len(steps),
            3,
            squeeze=False,
            figsize=(2.6 * (2 + ratio) + 0.8, 2.4 * len(steps)),
            gridspec_kw={"width_ratios": [1, 1, ratio]},
            layout="constrained",  # keeps the rows aligned beside the depth column's colour bar
        )
        for row, i in zip(axes, steps, strict=True):
            image = self._filmstrip_row(row, i)
        for ax, title in zip(axes[0], FILMSTRIP_COLUMNS, strict=True):
            ax.set_title(title, fontsize=10)
        viz.depth_colorbar(image, list(axes[:, 1]))
        viz.add_object_legend(fig, scene)
        return fig

    def _filmstrip_row(self, row, i: int):
        """Draw step `i` into three Axes; returns the depth image (for the shared colour bar)."""
        from clcot_kit.sim import viz

        poses, cam = self.trajectory.poses, self.preset.camera
        frame = self.world.camera.render(*poses[i])
        row[0].imshow(frame.rgb)
        depth = viz.show_depth(row[1], frame.depth, (cam.min_depth, cam.max_depth), colorbar=False)
        world_map = topdown_array(
            self.world.scene,
            agent_pose=poses[i],
            path=np.array([p[:2] for p in poses[: i + 1]]),
            shortest_path=self.shortest,
            target=self.trajectory.episode.object_category,
            agent_radius=self.preset.agent.radius,
        )
        row[2].imshow(world_map)
        last = ACTION_NAMES[self.trajectory.actions[i - 1]] if i > 0 else "start"
        row[0].set_ylabel(f"step {i}\n({last})", fontsize=9)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
        return depth

    def _check_step(self, i: int) -> None:
        if not 0 <= i < len(self):
            raise ValueError(
                f"step {i} is out of range; this trajectory has steps 0-{len(self) - 1}"
            )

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
        for key, action, name in key_map():
            button = w.Button(description=f"{name} [{key}]", tooltip=f"key {key}: {name}")
            button.on_click(lambda _b, a=action: act(a))
            buttons.append(button)
        keys = w.Text(placeholder="type keys: " + " ".join(KEYS), description="keys")

        def on_key(change):
            for ch in change["new"]:
                if ch in KEYS:
                    act(KEYS[ch])
            keys.value = ""

        keys.observe(on_key, names="value")
        save = w.Button(description="save episode", button_style="success")
        save.on_click(lambda _b: setattr(label, "value", f"saved to {self.save(save_path)}"))
        legend = w.HTML(legend_html(self.env.world.scene))
        return w.VBox([w.HBox(buttons), w.HBox([keys, save]), label, image, legend])

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget())
