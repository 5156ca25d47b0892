"""Configs, one dataclass per component, and the presets `tiny`, `small`, `paper`.

A preset is a set of overrides on the defaults. The defaults are the `small` preset (a laptop run of
a few minutes); `tiny` exists for CI and notebook tests; `paper` matches the paper's numbers
where a CPU allows. Every override says why it differs.

Select a preset by name (`get_preset("tiny")`) or through the `CLCOT_PRESET` environment variable
(`get_preset()`), which is how CI runs the notebooks on `tiny`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, replace

from clcot_kit.core import layout
from clcot_kit.core.config_annotate import (  # noqa: F401  (re-exported: one place to import configs)
    DEFAULT_MIN_AREA,
    AnnotateConfig,
    ConfidenceConfig,
    DetectorConfig,
    KnowledgeConfig,
    PlannerConfig,
)
from clcot_kit.core.config_demos import (  # noqa: F401  (re-exported)
    CleaningConfig,
    DemoConfig,
    SearcherConfig,
)
from clcot_kit.core.config_rules import RULES
from clcot_kit.core.config_sensors import (  # noqa: F401  (re-exported)
    SensorNoiseConfig,
    check_noise_config,
)
from clcot_kit.core.config_training import (  # noqa: F401  (re-exported)
    FinetuneConfig,
    PolicyConfig,
    PretrainConfig,
    VlmConfig,
)

PRESETS = ("tiny", "small", "paper")
DEFAULT_PRESET = "small"
HALLWAY = "hallway"
"""The room type of the spine every other room opens onto (it must be in data/rooms.csv)."""
DOOR_MARGIN = 0.15
"""Door edge to room corner, metres: a door never opens flush with a corner."""


@dataclass(frozen=True)
class HouseConfig:
    """Procedural house generator (clcot_kit.sim.house)."""

    min_rooms: int = 7
    """Fewest rooms in a house, the hallway included. Seven or more (issue 11) make exploring
    every room cost more than the step budget allows on some episodes, so knowing which rooms
    usually hold the target (the layout prior) pays off."""
    max_rooms: int = 10
    """Most rooms in a house (the paper preset allows 14, as large MP3D houses have)."""
    min_room_size: float = 2.6
    """Shortest side of a room, metres. Below ~2.5 m a room cannot hold a bed and a way past it."""
    max_room_size: float = 6.0
    """Longest side of a room, metres."""
    hallway_width: float = 1.4
    """Width of the connecting hallway, metres (1.2-1.5 m is usual in homes)."""
    wall_thickness: float = 0.1
    """Interior and exterior wall thickness, metres."""
    wall_height: float = 2.5
    """Ceiling height, metres (typical residential 2.4-2.7 m)."""
    door_width: float = 0.9
    """Door opening width, metres. With the agent's 0.36 m diameter this leaves room to turn."""
    furniture_fill: float = 1.0
    """Multiplier on the prior's expected object counts per room (0.5 = sparser houses)."""
    max_placement_tries: int = 40
    """Attempts to place one object before giving up on it (keeps generation time bounded)."""


@dataclass(frozen=True)
class AgentConfig:
    """The embodied agent and its action effects (Habitat's ObjectNav settings, NOTES.md)."""

    radius: float = 0.18
    """Agent body radius, metres (paper §IV-B). Houses are generated and verified for the
    preset's body (radius, height, grid cell and goal reach), so every room stays reachable."""
    height: float = 0.88
    """Agent height, metres; objects mounted entirely above it are not obstacles."""
    forward_step: float = 0.25
    """move_forward distance, metres."""
    turn_angle: float = 30.0
    """turn_left / turn_right angle, degrees."""
    pitch_step: float = 30.0
    """look_up / look_down angle, degrees."""
    max_pitch: float = 60.0
    """Camera pitch is clamped to [-max_pitch, max_pitch] degrees (two look actions either way)."""


@dataclass(frozen=True)
class CameraConfig:
    """Egocentric RGB-D camera (clcot_kit.sim.camera)."""

    height: int = 128
    """Image rows. The paper renders 480x640; 128x128 keeps a CPU step well under a millisecond."""
    width: int = 128
    """Image columns."""
    hfov: float = 79.0
    """Horizontal field of view, degrees (paper §IV-B)."""
    camera_height: float = 0.88
    """Camera height above the floor, metres."""
    min_depth: float = 0.5
    """Depth is clipped below this, metres (Habitat's MP3D setting)."""
    max_depth: float = 5.0
    """Depth is clipped above this, metres."""
    fog: float = 0.12
    """Brightness falls as 1 / (1 + fog * distance), so distance reads in the RGB image."""
    grain: float = 0.12
    """Surface grain: each 2 cm cell of every surface is darkened by up to this fraction (a
    hash of the cell, so it sticks to the surface). 0.12 spreads a flat colour over about as
    much as the per-instance variation does, so no colour is one value; 0 renders flat faces."""


@dataclass(frozen=True)
class NavConfig:
    """Occupancy grid and geodesic distances (clcot_kit.sim.geodesic)."""

    cell_size: float = 0.05
    """Grid cell, metres. The issue asks for <= 5 cm; Habitat's navmesh is finer, 5 cm is enough
    to resolve 0.9 m doors with a 0.18 m radius."""


@dataclass(frozen=True)
class TaskConfig:
    """ObjectNav episode rules (clcot_kit.sim.env)."""

    max_steps: int = 500
    """Episode length limit, then truncated (paper: 500)."""
    success_distance: float = 0.2
    """Stop within this distance of a target instance counts as success (paper: 0.2 m).
    Measured from the agent's body edge to the instance footprint (see clcot_kit.sim.world)."""
    min_visible_fraction: float = 0.005
    """The target counts as visible when its pixels cover at least this fraction of the frame."""
    success_reward: float = 2.5
    """Reward bonus on success (Habitat's ObjectNav success_reward)."""
    slack_reward: float = -0.01
    """Per-step reward (Habitat's slack_reward)."""
    min_start_distance: float = 1.0
    """Sampled episodes start at least this geodesic distance from the goal, metres."""
    max_start_distance: float = 30.0
    """...and at most this far."""


def goal_reach(agent: AgentConfig, task: TaskConfig) -> float:
    """The farthest the agent's centre may be from a target's footprint for a stop to succeed:
    its body edge within `success_distance` (metres). View points, success, the oracle's and the
    searcher's approach and the house generator's "approachable" check all use this one number."""
    return agent.radius + task.success_distance


@dataclass(frozen=True)
class SplitConfig:
    """Scene sets (paper Table I: 56 training scenes, 11 validation scenes)."""

    n_train_scenes: int = 14
    """Training scenes. The paper has 56; small uses a quarter so a laptop run takes minutes."""
    n_val_scenes: int = 4
    """Held-out validation scenes (paper: 11)."""
    subset_sizes: tuple[int, ...] = (7, 10, 14)
    """Nested training subsets, the analogues of MP3D-HD-35k/50k/70k (paper: 28, 40, 56)."""
    seed: int = 0
    """Base seed; scene i of a split is generated from a seed derived from it."""
    train_episodes_per_scene: int = 20
    """Episodes sampled per training scene by `python -m clcot_kit episodes`."""
    val_episodes_per_scene: int = 10
    """Episodes sampled per validation scene (the MP3D-Val analogue)."""


@dataclass(frozen=True)
class Preset:
    """All component configs of one preset."""

    name: str = DEFAULT_PRESET
    """Preset name."""
    seed: int = 0
    """Seed for every stage that does not take its own."""
    house: HouseConfig = field(default_factory=HouseConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    nav: NavConfig = field(default_factory=NavConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    splits: SplitConfig = field(default_factory=SplitConfig)
    searcher: SearcherConfig = field(default_factory=SearcherConfig)
    demos: DemoConfig = field(default_factory=DemoConfig)
    cleaning: CleaningConfig = field(default_factory=CleaningConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    knowledge: KnowledgeConfig = field(default_factory=KnowledgeConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    confidence: ConfidenceConfig = field(default_factory=ConfidenceConfig)
    annotate: AnnotateConfig = field(default_factory=AnnotateConfig)
    noise: SensorNoiseConfig = field(default_factory=SensorNoiseConfig)
    vlm: VlmConfig = field(default_factory=VlmConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)


def _tiny() -> Preset:
    base = Preset(name="tiny")
    return replace(
        base,
        # Small houses (3-4 rooms) so CI generates a scene in well under a second.
        house=replace(base.house, min_rooms=3, max_rooms=4, max_room_size=4.5),
        # 64x64 frames: enough to see objects, cheap enough for many steps in notebook tests.
        camera=replace(base.camera, height=64, width=64),
        # Short episodes: CI only checks that things run and are consistent.
        task=replace(base.task, max_steps=150),
        # Tens of demonstrations, collected in seconds; a 150-step cap keeps the cleaning rules
        # meaningful on short episodes (raw runs go to 300 so some exceed it).
        # A bad-start rate of 20% so that CI's few episodes include planted starts.
        demos=replace(
            base.demos, train_per_scene=5, val_per_scene=5, raw_max_steps=300, bad_start_rate=0.2
        ),
        cleaning=replace(base.cleaning, max_steps=150),
        splits=replace(
            base.splits,
            n_train_scenes=4,
            n_val_scenes=2,
            subset_sizes=(2, 3, 4),
            train_episodes_per_scene=3,
            val_episodes_per_scene=3,
        ),
        # A 32-wide, 1+1-layer VLM on the 64x64 frames (4 image tokens): CI trains both stages in
        # seconds; it checks the machinery, not what the model learns.
        vlm=replace(
            base.vlm,
            image_size=64,
            vision_hidden=32,
            vision_layers=1,
            text_hidden=32,
            text_layers=1,
            heads=2,
        ),
        pretrain=replace(
            base.pretrain, caption_frames=48, qa_repeats=1, steps=30, batch_size=8, warmup_steps=5
        ),
        finetune=replace(
            base.finetune,
            max_steps=20,
            batch_size=8,
            warmup_steps=2,
            save_steps=10,
            logging_steps=5,
        ),
        # CI's 20-step models write word salad up to the answer cap: 6 tokens (not 40) keep a
        # 150-step episode of 6 rounds within seconds. One process: CI's few episodes take less
        # time than starting a second (~4 s of imports).
        policy=replace(base.policy, batch_size=4, max_answer_tokens=6, workers=1),
    )


def _paper() -> Preset:
    base = Preset(name="paper")
    return replace(
        base,
        # MP3D houses range from a few rooms to large multi-room homes.
        house=replace(base.house, min_rooms=7, max_rooms=14),
        # The paper's sensor resolution (h x w).
        camera=replace(base.camera, height=480, width=640),
        # The paper's split: 56 training scenes (28 / 40 / 56 subsets) and 11 validation scenes.
        # Episodes: MP3D-Val has ~200 per scene; 100 keeps a CPU evaluation within minutes.
        splits=replace(
            base.splits,
            n_train_scenes=56,
            n_val_scenes=11,
            subset_sizes=(28, 40, 56),
            train_episodes_per_scene=100,
            val_episodes_per_scene=100,
        ),
        # Demonstrations: the paper's counts divided by one factor, 10, so collection runs in a
        # few CPU hours: 70,176 / 56 / 10 = 125 per training scene, 2,195 / 11 / 10 = 20 per
        # validation scene. Stored frames are 120x160 (stride 4); full frames re-render exactly.
        demos=replace(base.demos, train_per_scene=125, val_per_scene=20, frame_stride=4),
        # Sample PNGs at 120x160, as the stored frames: full-size ones would take ~100 KB each,
        # tens of GB for the paper's sample count.
        annotate=replace(base.annotate, image_stride=4),
        # A wider, deeper compact VLM for a CPU-days run (a GPU user sets finetune.base_model to
        # a real InternVL checkpoint instead); the 120x160 sample images are resized to 128.
        vlm=replace(base.vlm, vision_hidden=256, vision_layers=4, text_hidden=256, text_layers=4),
        pretrain=replace(base.pretrain, caption_frames=20000, steps=10000),
        # Table II exactly: lr 3e-4, batch 16 x accumulation 4, weight decay 0.006, warm-up 500,
        # 3 epochs, no step cap.
        finetune=replace(
            base.finetune,
            learning_rate=3e-4,
            gradient_accumulation=4,
            warmup_steps=500,
            max_steps=-1,
            save_steps=500,
        ),
    )


def get_preset(name: str | None = None, **overrides) -> Preset:
    """Return a preset by name, or the one named by `CLCOT_PRESET` (default `small`).

    `overrides` replace top-level fields, e.g. `get_preset("tiny", seed=3)`.
    """
    name = name or os.environ.get("CLCOT_PRESET", DEFAULT_PRESET)
    builders = {"tiny": _tiny, "small": lambda: Preset(name="small"), "paper": _paper}
    if name not in builders:
        raise ValueError(f"unknown preset {name!r}; allowed values: {', '.join(PRESETS)}")
    preset = builders[name]()
    known = {f.name for f in fields(Preset)}
    unknown = set(overrides) - known
    if unknown:
        raise ValueError(f"unknown preset field(s) {sorted(unknown)}; allowed: {sorted(known)}")
    return validate(replace(preset, **overrides))


def validate(preset: Preset) -> Preset:
    """Raise ValueError naming the field when a preset value is out of range; return the preset."""
    for path, ok, allowed in RULES:
        section, name = path.split(".")
        value = getattr(getattr(preset, section), name)
        if not ok(value):
            raise ValueError(
                f"preset {preset.name!r}: {path} = {value!r} is not allowed ({allowed})"
            )
    check_house_config(preset.house, preset.agent, preset.nav)
    check_noise_config(preset.noise)
    c, s, t = preset.camera, preset.splits, preset.task
    if t.min_start_distance > t.max_start_distance:
        raise ValueError(
            f"task.min_start_distance ({t.min_start_distance}) > "
            f"task.max_start_distance ({t.max_start_distance})"
        )
    if c.min_depth >= c.max_depth:
        raise ValueError(f"camera.min_depth ({c.min_depth}) >= camera.max_depth ({c.max_depth})")
    if list(s.subset_sizes) != sorted(s.subset_sizes) or max(s.subset_sizes) > s.n_train_scenes:
        raise ValueError(
            f"splits.subset_sizes {s.subset_sizes} must ascend and not exceed "
            f"splits.n_train_scenes ({s.n_train_scenes})"
        )
    a = preset.annotate
    if a.export_dataset not in a.datasets:
        raise ValueError(
            f"preset {preset.name!r}: annotate.export_dataset = {a.export_dataset!r} is not one of "
            f"annotate.datasets {a.datasets}"
        )
    return preset


def check_house_config(
    cfg: HouseConfig, agent: AgentConfig | None = None, nav: NavConfig | None = None
) -> HouseConfig:
    """ValueError naming the field when a HouseConfig value cannot make a valid house for this
    agent on this grid (the defaults when not given); the generator and `validate` both call it."""
    agent, nav = agent or AgentConfig(), nav or NavConfig()
    if HALLWAY not in layout.ROOM_TYPES:
        raise ValueError(f"{layout.DATA_DIR / 'rooms.csv'} must define the room type {HALLWAY!r}")
    others = [t for n, t in layout.ROOM_TYPES.items() if n != HALLWAY and t.p_in_house > 0]
    capacity = 1 + sum(t.max_count for t in others)
    squeeze = 2 * (agent.radius + nav.cell_size * (1 + math.sqrt(0.5)))  # agent on the grid
    rules = [
        ("min_rooms", cfg.min_rooms >= 2, ">= 2 (the hallway and one room)"),
        ("max_rooms", cfg.max_rooms >= cfg.min_rooms, f">= house.min_rooms ({cfg.min_rooms})"),
        ("max_rooms", cfg.max_rooms <= capacity, f"<= {capacity} (sum of max_count in rooms.csv)"),
        ("door_width", cfg.door_width > squeeze, f"> {squeeze:.2f} m so the agent fits through"),
        (
            "min_room_size",
            cfg.min_room_size >= cfg.door_width + 2 * DOOR_MARGIN,
            f">= door_width + {2 * DOOR_MARGIN} m so a door fits in every wall",
        ),
        ("max_room_size", cfg.max_room_size >= cfg.min_room_size, ">= house.min_room_size"),
        ("hallway_width", cfg.hallway_width > squeeze, f"> {squeeze:.2f} m so the agent fits"),
        ("wall_thickness", cfg.wall_thickness > 0, "> 0"),
        ("wall_height", cfg.wall_height > agent.height, f"> the agent height {agent.height} m"),
        ("furniture_fill", cfg.furniture_fill >= 0, ">= 0"),
        ("max_placement_tries", cfg.max_placement_tries >= 1, ">= 1"),
    ]
    for name in (f.name for f in fields(cfg)):  # NaN passes no comparison: say so plainly
        value = getattr(cfg, name)
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise ValueError(f"house.{name} = {value!r} must be a finite number")
    for name, ok, allowed in rules:
        if not ok:
            raise ValueError(f"house.{name} = {getattr(cfg, name)!r} is not allowed ({allowed})")
    return cfg
