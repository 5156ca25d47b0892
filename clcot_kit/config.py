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

PRESETS = ("tiny", "small", "paper")
DEFAULT_PRESET = "small"
# what the annotation stage may be told to use, per round (AnnotateConfig)
ANNOTATE_VARIANTS = ("pure_text", "standard_cot", "hcot")
P1_ANSWERERS = ("detector", "truth", "transformers")
KNOWLEDGE_ANSWERERS = ("embedding", "cooccurrence", "prior", "transformers")
L2_ANSWERERS = ("planner", "transformers")


@dataclass(frozen=True)
class HouseConfig:
    """Procedural house generator (clcot_kit.house)."""

    min_rooms: int = 4
    """Fewest rooms in a house."""
    max_rooms: int = 7
    """Most rooms in a house (the paper preset allows 12, as large MP3D houses have)."""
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
    """Agent body radius, metres (paper §IV-B). Houses are generated and verified for the default
    body; with another radius episodes stay solvable (sampling checks the real grid), but a room
    may become unreachable."""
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
    """Egocentric RGB-D camera (clcot_kit.camera)."""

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


@dataclass(frozen=True)
class NavConfig:
    """Occupancy grid and geodesic distances (clcot_kit.geodesic)."""

    cell_size: float = 0.05
    """Grid cell, metres. The issue asks for <= 5 cm; Habitat's navmesh is finer, 5 cm is enough
    to resolve 0.9 m doors with a 0.18 m radius."""


@dataclass(frozen=True)
class TaskConfig:
    """ObjectNav episode rules (clcot_kit.env)."""

    max_steps: int = 500
    """Episode length limit, then truncated (paper: 500)."""
    success_distance: float = 0.2
    """Stop within this distance of a target instance counts as success (paper: 0.2 m).
    Measured from the agent's body edge to the instance footprint (see clcot_kit.world)."""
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
class DemoConfig:
    """Raw demonstration collection (clcot_kit.collect): the analogue of Habitat-Web data."""

    train_per_scene: int = 24
    """Raw human-like demonstrations per training scene. The paper has ~1,250 (70k / 56); small
    keeps a laptop collection to a few minutes."""
    val_per_scene: int = 50
    """Raw demonstrations per validation scene (MP3D-Val has ~200 episodes per scene); 200 on
    small, so the calibrated SR of the searcher is known to about +-3%."""
    bad_start_rate: float = 0.05
    """Share of raw episodes whose start is planted off the floor graph, as crowd-sourced episode
    files contain: half overlap furniture (not navigable), half stand inside a footprint (cannot
    reach anything). Habitat-Web's cleaning removed ~23% of its trajectories in all."""
    raw_max_steps: int = 1000
    """Step limit while collecting. People were not cut off at 500, so the raw set keeps longer
    episodes for cleaning to cap, as the paper's did."""
    frame_stride: int = 1
    """Stored frames keep every `frame_stride`-th row and column of the camera image (frames
    re-render exactly from the poses at full size, so storage may be coarser)."""
    workers: int = 0
    """Collection processes; 0 uses every core."""


@dataclass(frozen=True)
class CleaningConfig:
    """Dataset cleaning (clcot_kit.cleaning), paper §IV-A."""

    max_steps: int = 500
    """Trajectories longer than this are removed (the paper caps at 500 steps)."""
    class_balance_ratio: float = 1.5
    """After removing defects, no target class keeps more than this times the median class count
    (extra trajectories are dropped at random, seeded): 'balanced across object classes'."""
    scene_type_balance_ratio: float = 1.5
    """The same cap across scene types (houses binned by size: compact, medium, large)."""


DEFAULT_MIN_AREA = 0.001
"""One 14-pixel patch of Qwen-VL's 448x448 input is 1/1024 of the image: anything smaller is below
the resolution at which the VLM sees objects at all."""


@dataclass(frozen=True)
class DetectorConfig:
    """Error model of the simulated VLM detector. The defaults give a noisy small VLM: on random
    poses of the small preset ~19% of frames carry at least one error (per frame: misses 0.12,
    confusions 0.06, side errors 0.02, false positives 0.03; tiny: ~14%) and confidence separates
    right from wrong detections with an AUROC of ~0.83."""

    min_area: float = DEFAULT_MIN_AREA
    """Objects covering less than this fraction of the frame are never reported (too few pixels
    for the VLM's patches; see DEFAULT_MIN_AREA)."""
    small_area: float = 0.01
    """Below this area (about ten Qwen-VL patches) misses start to rise; above it size is no
    obstacle."""
    miss_small: float = 0.2
    """Miss probability from size alone at `min_area`: a one-patch object is missed 1 in 5."""
    near_distance: float = 2.5
    """Metres; nearer objects are not missed for distance. Most of a room is within 2.5 m."""
    far_distance: float = 5.0
    """Metres where the distance term peaks: the camera's depth limit, beyond which fog and
    resolution make objects hard to name."""
    miss_far: float = 0.08
    """Miss probability from distance alone at `far_distance`: small, as far objects are usually
    small too and the size term already counts that."""
    miss_occluded: float = 0.1
    """Miss probability of a fully occluded object, scaled linearly by `occluded_fraction` (a
    generous proxy, which often reads 0.3-0.5 for partly hidden objects, hence the small weight)."""
    confusion_rate: float = 0.3
    """Scale on the absolute per-pair probabilities of `data/detector_confusions.csv` (which list
    a poor view's rates); a clear view confuses look-alikes in ~1-2% of detections."""
    confusion_difficulty_gain: float = 2.0
    """Confusions of a maximally hard object (small, far, hidden) are 1 + gain = 3 times as
    likely as of a clear one."""
    side_error_rate: float = 0.01
    """Probability that the reported side moves to a neighbouring third: rare, as a VLM's
    left / right is reliable."""
    distance_noise: float = 0.15
    """Relative standard deviation of the reported distance: VLMs guess metres from monocular
    cues and are off by 10-20%."""
    false_positive_rate: float = 0.03
    """Expected hallucinated objects per frame (Poisson): one frame in ~33 names an object that
    is not there, a small VLM's rate on uncluttered rooms."""
    false_positive_in_context: float = 0.7
    """Weight of the room's object prior in a false positive's category (the rest is uniform):
    hallucinations follow context."""
    false_positive_area: tuple[float, float] = (0.002, 0.02)
    """Range of the area reported for a false positive: hallucinations are small things."""
    false_positive_distance: tuple[float, float] = (1.0, 5.0)
    """Range of the distance reported for a false positive, metres."""
    confidence_clear: float = 2.5
    """Confidence logit of a clear, correct detection (sigmoid 2.5 = 0.92)."""
    confidence_difficulty_slope: float = 2.5
    """Logit lost at maximal difficulty: a barely visible object scores about 0.5."""
    confidence_error_penalty: float = 1.0
    """Logit lost by a confused or side-shifted detection (a VLM hedges on look-alikes)."""
    false_positive_logit: float = -0.3
    """Mean confidence logit of a hallucination (sigmoid -0.3 = 0.43): low-ish, but with the noise
    some score as high as real objects."""
    confidence_noise: float = 0.7
    """Standard deviation of the logit noise: makes confidence informative but imperfect."""
    max_detections: int = 6
    """A VLM asked what it sees names a few things: the largest six are kept."""
    confusions_path: str | None = None
    """Confusion table to read; None means data/detector_confusions.csv."""

    def __post_init__(self) -> None:
        _check_detector_config(self)


def _check_detector_config(cfg: DetectorConfig) -> None:
    probabilities = ("miss_small", "miss_far", "miss_occluded", "side_error_rate")
    probabilities += ("false_positive_in_context",)
    for name in probabilities:
        if not 0.0 <= getattr(cfg, name) <= 1.0:
            raise ValueError(f"DetectorConfig.{name} must be in [0, 1], got {getattr(cfg, name)}")
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        numbers = value if isinstance(value, tuple) else (value,)
        for v in numbers:
            if isinstance(v, float | int) and not math.isfinite(v):
                raise ValueError(f"DetectorConfig.{f.name} must be finite, got {value}")
    non_negative = ("confusion_rate", "confusion_difficulty_gain", "distance_noise")
    non_negative += ("false_positive_rate", "confidence_difficulty_slope", "confidence_noise")
    non_negative += ("confidence_error_penalty",)
    for name in non_negative:
        if getattr(cfg, name) < 0.0:
            raise ValueError(f"DetectorConfig.{name} must be >= 0, got {getattr(cfg, name)}")
    if not 0.0 < cfg.min_area < cfg.small_area <= 1.0:
        raise ValueError(
            f"DetectorConfig needs 0 < min_area < small_area <= 1, "
            f"got {cfg.min_area}, {cfg.small_area}"
        )
    if not 0.0 <= cfg.near_distance < cfg.far_distance:
        raise ValueError(
            f"DetectorConfig needs 0 <= near_distance < far_distance, "
            f"got {cfg.near_distance}, {cfg.far_distance}"
        )
    for name in ("false_positive_area", "false_positive_distance"):
        low, high = getattr(cfg, name)
        if not 0.0 <= low <= high:
            raise ValueError(f"DetectorConfig.{name} must be (low, high), 0 <= low <= high")
    if cfg.max_detections < 1:
        raise ValueError(f"DetectorConfig.max_detections must be >= 1, got {cfg.max_detections}")


@dataclass(frozen=True)
class KnowledgeConfig:
    """Settings of the three knowledge sources (clcot_kit.knowledge)."""

    prior_floor: float = 0.01
    """P(category | room) used by `PriorKnowledge` for pairs the prior never lists. Without it one
    odd detection (a towel seen through a bedroom door) would veto a room outright; 0.01 is below
    every listed probability (the smallest is 0.05), so listed pairs still dominate."""
    laplace_alpha: float = 1.0
    """Pseudo-count of `CooccurrenceKnowledge`: (k + a) / (n + 2a). 1 is the posterior mean under
    a uniform prior: a pair unseen in a few training houses is unlikely, not impossible, and a
    room type absent from training answers 0.5 ("don't know") instead of 0 / 0."""
    object_template: str = "a house with a {o}"
    """Sentence embedded for each category ({o}: the name with spaces). Best of the wordings
    tried against the prior (module docstring)."""
    room_template: str = "a house with a {r}"
    """Sentence embedded for each room type ({r}), the same framing as the objects."""
    temperature: float = 0.07
    """Softmax temperature turning cosine similarities into P(room | object). Cosines of this
    model spread over only ~0.3; 0.07 minimised the KL divergence to the prior's P(room | object)
    (0.55 nats; 0.03 gives 1.04, 0.15 gives 0.68). One scalar, so little of the prior leaks in."""
    room_similarity_logistic: tuple[float, float] = (0.64, 0.05)
    """(midpoint, width): target_in_room = 1 / (1 + exp(-(cos - midpoint) / width)) for the cosine
    of an object and a room sentence. A logistic rather than a clipped line keeps every rank (no
    ties at 0 or 1). The width is a sixth of the table's 5th-95th percentile spread (0.43-0.73);
    the midpoint is its 75th percentile, where 47% of the pairs score >= 0.3 (the annotator's L1
    threshold), as 47% of the prior's pairs are possible at all. One base rate, no per-cell fit:
    at the median (0.58) 72% said yes and L1 agreed with the prior on 53% of pairs (now 72%)."""
    object_similarity_logistic: tuple[float, float] = (0.63, 0.05)
    """The same for `relevance`, the cosine of two object sentences: the midpoint is the 85th
    percentile, so 15% of pairs reach 0.5 (P3's threshold), the prior's share (agreement with the
    prior's relevant / not: 79%; 58% at the median). Direct object-object similarity matched the
    prior better (Spearman 0.46) than going through the rooms (0.43)."""
    decimals: int = 4
    """Similarities are rounded to this many decimals, so tables (and every answer) are identical
    across machines and thread counts, and a JSON cache reproduces them exactly."""


@dataclass(frozen=True)
class PlannerConfig:
    """The L2 answerer (clcot_kit.planner): perception -> high-level suggestion."""

    hallucination_rate: float = 0.1
    """Chance that the suggestion is replaced by a random other kind: a fluent but wrong answer of
    the kind GPT-3.5 gives now and then; 10% gives the closed loop something to catch without
    drowning the signal."""
    relevance_threshold: float = 0.5
    """P3 relevance at or above which an object is worth approaching ("likely near the target")."""
    plausible_threshold: float = 0.3
    """L1 says yes when the knowledge source's P(target in room type) is at least this: a third is
    about where people would still search a room (a towel in a bedroom, a chair in a kitchen)."""
    stop_distance: float = 1.0
    """Suggest stop when the target is detected within this many metres (the median depth of its
    pixels: about 0.5 m when the body is within the 0.2 m success distance of it)."""
    blocked_distance: float = 0.6
    """Suggest turning around when the way straight ahead is free for less than this (m): less
    than two forward steps."""


@dataclass(frozen=True)
class ConfidenceConfig:
    """Closed-loop confidence and the adaptive loss weight (clcot_kit.confidence, paper §III-D)."""

    detection_weight: float = 0.5
    """Share of detection certainty in c (the rest is the suggestion's alignment with the human):
    equal parts, as the paper names the two signals side by side."""
    compatible_score: float = 0.5
    """Alignment score of a compatible action (agree scores 1, contradict 0): half-way."""
    empty_view_certainty: float = 0.6
    """Detection certainty when nothing is detected: not certain, not suspect either."""
    alpha: float = 10.0
    """Sharpness of w = 1 / (1 + exp(-alpha (c - beta))). The paper gives no value; 10 makes the
    weight go from 0.12 to 0.88 as c moves 0.2 either side of beta."""
    beta: float = 0.5
    """Threshold of the weight: samples with c = beta get weight 0.5. The middle of [0, 1]."""


@dataclass(frozen=True)
class AnnotateConfig:
    """The H-CoT generator and QA datasets (clcot_kit.annotate, paper §III-C and §IV-B)."""

    variant: str = "hcot"
    """Conversation template (data/prompts/<variant>.toml): pure_text, standard_cot or hcot, the
    rows of Table IV. `python -m clcot_kit annotate --variant V` sets it."""
    datasets: tuple[str, ...] = ("hd70k", "hd50k", "hd35k", "hd35k_c16")
    """Cleaned training sets (demos/clean/<name>.jsonl) to turn into QA datasets."""
    image_stride: int = 1
    """Sample images keep every k-th row and column of the camera frame (detection still sees the
    full frame). 1 on tiny and small; the paper preset stores 120x160 instead of 480x640."""
    export_dataset: str = "hd70k"
    """The dataset `annotate` also writes in InternVL's chat format (others on request:
    `python -m clcot_kit export --dataset D`); one export, because each copies the samples' text."""
    keep_forward_every: int = 4
    """Which steps become samples: within each run of identical actions keep the first and then
    every k-th. For move_forward k = 4, as DivScene keeps one in four forward moves: consecutive
    forward frames are near-duplicates."""
    keep_turn_every: int = 3
    """The same for turn_left / turn_right runs: a look-around is 12 turns in a row, and every third
    view (90 degrees apart) shows something new. Stop and look up/down steps are always kept."""
    p1: str = "detector"
    """P1 answerer: detector (simulated VLM detector), truth (perfect detections), transformers."""
    p2: str = "cooccurrence"
    """P2 answerer: cooccurrence (object-room statistics counted from the training scenes),
    embedding (all-MiniLM-L6-v2, a real pretrained sentence model), prior (the generator's own
    prior, an upper bound), or transformers. The paper asks Qwen-7B, whose household common sense
    is far better than MiniLM's: on small, co-occurrence gets L1 wrong 29% of the time and MiniLM
    62% (notebook 03), so co-occurrence is the closer stand-in."""
    p3: str = "cooccurrence"
    """P3 answerer, same choices as p2."""
    l1: str = "cooccurrence"
    """L1 answerer, same choices as p2."""
    l2: str = "planner"
    """L2 answerer: planner (rule-based, with hallucinations) or transformers."""
    model_path: str = ""
    """Local Hugging Face model folder for rounds answered by `transformers` (no download)."""
    salient_area: float = 0.02
    """P1 counts as wrong if it misses an object covering at least this fraction of the frame
    (smaller misses are forgiven: a person describing a view leaves out the specks too)."""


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
    demos: DemoConfig = field(default_factory=DemoConfig)
    cleaning: CleaningConfig = field(default_factory=CleaningConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    knowledge: KnowledgeConfig = field(default_factory=KnowledgeConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    confidence: ConfidenceConfig = field(default_factory=ConfidenceConfig)
    annotate: AnnotateConfig = field(default_factory=AnnotateConfig)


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
    )


def _paper() -> Preset:
    base = Preset(name="paper")
    return replace(
        base,
        # MP3D houses range from a few rooms to large multi-room homes.
        house=replace(base.house, min_rooms=4, max_rooms=12),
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


# (field path, test, what is allowed), checked by `validate`: a bad value fails early, by name.
# House rules live beside the generator (clcot_kit.house.check_house_config), which validate calls.
_RULES = [
    ("agent.radius", lambda v: v > 0, "> 0"),
    ("agent.forward_step", lambda v: v > 0, "> 0"),
    ("agent.turn_angle", lambda v: 0 < v < 180, "in (0, 180) degrees"),
    ("agent.pitch_step", lambda v: 0 < v < 90, "in (0, 90) degrees"),
    ("agent.max_pitch", lambda v: 0 <= v < 90, "in [0, 90) degrees"),
    ("camera.height", lambda v: v >= 8, ">= 8 pixels"),
    ("camera.width", lambda v: v >= 8, ">= 8 pixels"),
    ("camera.hfov", lambda v: 0 < v < 180, "in (0, 180) degrees"),
    ("camera.min_depth", lambda v: v >= 0, ">= 0"),
    ("nav.cell_size", lambda v: 0 < v <= 0.05, "in (0, 0.05] metres (the issue's <= 5 cm)"),
    ("task.max_steps", lambda v: v >= 1, ">= 1"),
    ("task.success_distance", lambda v: v > 0, "> 0"),
    ("task.min_visible_fraction", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("task.min_start_distance", lambda v: v >= 0, ">= 0"),
    ("splits.n_train_scenes", lambda v: v >= 1, ">= 1"),
    ("splits.n_val_scenes", lambda v: v >= 1, ">= 1"),
    ("demos.train_per_scene", lambda v: v >= 0, ">= 0"),
    ("demos.val_per_scene", lambda v: v >= 0, ">= 0"),
    ("demos.bad_start_rate", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("demos.raw_max_steps", lambda v: v >= 1, ">= 1"),
    ("demos.frame_stride", lambda v: v >= 1, ">= 1"),
    ("demos.workers", lambda v: v >= 0, ">= 0 (0 = every core)"),
    ("cleaning.max_steps", lambda v: v >= 1, ">= 1"),
    ("cleaning.class_balance_ratio", lambda v: v >= 1, ">= 1"),
    ("cleaning.scene_type_balance_ratio", lambda v: v >= 1, ">= 1"),
    ("planner.hallucination_rate", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("planner.relevance_threshold", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("planner.plausible_threshold", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("planner.stop_distance", lambda v: v > 0, "> 0"),
    ("planner.blocked_distance", lambda v: v >= 0, ">= 0"),
    ("confidence.detection_weight", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("confidence.compatible_score", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("confidence.empty_view_certainty", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("confidence.alpha", lambda v: v > 0, "> 0"),
    ("confidence.beta", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("annotate.variant", lambda v: v in ANNOTATE_VARIANTS, f"one of {ANNOTATE_VARIANTS}"),
    ("annotate.keep_forward_every", lambda v: v >= 1, ">= 1"),
    ("annotate.keep_turn_every", lambda v: v >= 1, ">= 1"),
    ("annotate.p1", lambda v: v in P1_ANSWERERS, f"one of {P1_ANSWERERS}"),
    ("annotate.p2", lambda v: v in KNOWLEDGE_ANSWERERS, f"one of {KNOWLEDGE_ANSWERERS}"),
    ("annotate.p3", lambda v: v in KNOWLEDGE_ANSWERERS, f"one of {KNOWLEDGE_ANSWERERS}"),
    ("annotate.l1", lambda v: v in KNOWLEDGE_ANSWERERS, f"one of {KNOWLEDGE_ANSWERERS}"),
    ("annotate.l2", lambda v: v in L2_ANSWERERS, f"one of {L2_ANSWERERS}"),
    ("annotate.salient_area", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("annotate.image_stride", lambda v: v >= 1, ">= 1"),
]


def validate(preset: Preset) -> Preset:
    """Raise ValueError naming the field when a preset value is out of range; return the preset."""
    for path, ok, allowed in _RULES:
        section, name = path.split(".")
        value = getattr(getattr(preset, section), name)
        if not ok(value):
            raise ValueError(
                f"preset {preset.name!r}: {path} = {value!r} is not allowed ({allowed})"
            )
    from clcot_kit.house import check_house_config  # house imports config: import here

    check_house_config(preset.house)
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
