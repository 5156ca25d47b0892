"""The annotation stage's configs (paper §III-C, §III-D, §IV-B), one frozen dataclass each.

Kept apart from clcot_kit.core.config (which re-exports them and holds them in `Preset`) so that
each file stays readable: the simulator and demonstrations there, the H-CoT annotator here. Which
answerers and variants exist is not listed here: the answerer names are checked against the
registries of clcot_kit.hcot.answerers, the variant against the files of data/prompts
(clcot_kit.hcot.prompts.variant_names), when the annotate stage starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

DEFAULT_MIN_AREA = 0.001
"""One 14-pixel patch of Qwen-VL's 448x448 input is 1/1024 of the image: anything smaller is below
the resolution at which the VLM sees objects at all."""


@dataclass(frozen=True)
class DetectorConfig:
    """Error model of the simulated VLM detector. The defaults give a noisy small VLM: most frames
    are described right, and a minority carry a miss, a confusion, a side error or a
    hallucination, which the detector's confidence tends to flag. Notebook 03 prints how often P1
    is wrong per kind of error, each variant's qa/<variant>/summary.json the P1 error rate and how
    well confidence finds wrong samples (AUROC), per dataset."""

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
    category_miss_rate: float = 0.5
    """Scale on each category's measured miss rate (the `none` rows of
    `data/detector_confusions.csv`, the perception-gap CNN's held-out misses): 1 keeps the
    measured rates, 0 leaves only the size, distance and occlusion misses above. 0.5: the table
    says *which* categories are hard in these frames, but it was measured on a CNN trained for
    a quarter of an hour on one CPU thread (mean F1 0.62, benchmarks/RESULTS.md), far weaker
    than the paper's Qwen-VL; at 1 the detector would miss 4 in 10 toilets and showers."""
    confusion_rate: float = 0.5
    """Scale on the absolute per-pair probabilities of `data/detector_confusions.csv`, which are
    measured (the perception-gap CNN's held-out confusions, `benchmarks/perception_gap.py`): 1
    keeps them as measured for a clear view; 0.5 for the same reason as `category_miss_rate`."""
    confusion_difficulty_gain: float = 1.0
    """Confusions of a maximally hard object (small, far, hidden) are 1 + gain = 2 times as
    likely as of a clear one (the CNN's table averages over easy and hard views)."""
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
    non_negative += ("category_miss_rate",)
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
    """Settings of the three knowledge sources (clcot_kit.hcot.knowledge)."""

    prior_floor: float = 0.01
    """P(category | room) used by `PriorKnowledge` for pairs the prior never lists. Without it one
    odd detection (a towel seen through a bedroom door) would veto a room outright; 0.01 is below
    every probability data/room_object_prior.csv lists, so listed pairs still dominate."""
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
    """Softmax temperature turning cosine similarities into P(room | object). This model's
    cosines spread over a narrow range, so the temperature is small; 0.07 minimised the KL
    divergence to the prior's P(room | object) among the temperatures tried. One scalar, so little
    of the prior leaks in (notebook 03 prints how the embedding agrees with the prior)."""
    room_similarity_logistic: tuple[float, float] = (0.64, 0.05)
    """(midpoint, width): target_in_room = 1 / (1 + exp(-(cos - midpoint) / width)) for the cosine
    of an object and a room sentence. A logistic rather than a clipped line keeps every rank (no
    ties at 0 or 1). The width is a sixth of the table's 5th-95th percentile spread; the midpoint
    is its 75th percentile, where the share of pairs at or above L1's threshold
    (PlannerConfig.plausible_threshold) equals the share of the prior's pairs that are possible at
    all. One base rate, no per-cell fit (a midpoint at the median said yes far too often)."""
    object_similarity_logistic: tuple[float, float] = (0.63, 0.05)
    """The same for `relevance`, the cosine of two object sentences: the midpoint is the 85th
    percentile, so the share of pairs reaching P3's threshold (PlannerConfig.relevance_threshold)
    is the prior's share. Direct object-object similarity matched the prior better (Spearman
    correlation) than going through the rooms (`agreement_with_prior` prints relevance_rho)."""
    decimals: int = 4
    """Similarities are rounded to this many decimals, so tables (and every answer) are identical
    across machines and thread counts, and a JSON cache reproduces them exactly."""


@dataclass(frozen=True)
class PlannerConfig:
    """The L2 answerer (clcot_kit.hcot.planner): perception -> high-level suggestion."""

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
    """Closed-loop confidence and the adaptive loss weight (clcot_kit.hcot.confidence, paper
    §III-D)."""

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
    """The H-CoT generator and QA datasets (clcot_kit.hcot.annotate, paper §III-C and §IV-B)."""

    variant: str = "hcot"
    """Conversation template (data/prompts/<variant>.toml): one of
    clcot_kit.hcot.prompts.variant_names(), Table V's rows (pure_text, standard_cot, hcot) or a
    file you add. `python -m clcot_kit annotate --variant V` sets it."""
    datasets: tuple[str, ...] = ("hd70k", "hd50k", "hd35k", "hd35k_c16")
    """Cleaned training sets (demos/clean/<name>.jsonl) to turn into QA datasets: keys of Table
    I's training rows (clcot_kit.core.datasets.TRAINING_KEYS), checked when annotation starts."""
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
    """P1 answerer (clcot_kit.hcot.answerers.PERCEPTION): detector (simulated VLM detector),
    truth (perfect detections) or transformers (the paper: Qwen-VL-Chat)."""
    p2: str = "cooccurrence"
    """P2 answerer, a knowledge answerer (clcot_kit.hcot.answerers.KNOWLEDGE): cooccurrence
    (object-room statistics counted from the training scenes), embedding (all-MiniLM-L6-v2, a real
    pretrained sentence model), prior (the generator's own prior, an upper bound), transformers,
    or any registered source. The paper asks Qwen-7B, whose household common sense is far better
    than MiniLM's: co-occurrence makes fewer P2 / L1 mistakes than MiniLM (notebook 03 compares
    the sources' error rates), so it is the closer stand-in."""
    p3: str = "cooccurrence"
    """P3 answerer, same choices as p2 (the paper: Qwen-7B)."""
    l1: str = "cooccurrence"
    """L1 answerer, same choices as p2 (the paper gives scene-level reasoning to GPT-3.5-turbo;
    here the same source as P2 and P3, so L1 judges the room with the knowledge P2 named it by)."""
    l2: str = "planner"
    """L2 answerer (clcot_kit.hcot.answerers.PLANNING): planner (rule-based, with
    hallucinations) or transformers (the paper: GPT-3.5-turbo)."""
    model_path: str = ""
    """Local Hugging Face model folder for rounds answered by `transformers` (no download)."""
    salient_area: float = 0.02
    """P1 counts as wrong if it misses an object covering at least this fraction of the frame
    (smaller misses are forgiven: a person describing a view leaves out the specks too)."""
