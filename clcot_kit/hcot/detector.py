"""A simulated VLM object detector: the answerer of H-CoT round P1 (subgoal detection).

The paper asks Qwen-VL-Chat "which objects do you see, and where?" for every annotated frame. We
cannot run Qwen-VL offline, but our renderer knows the truth: the instance map says which box
every pixel shows. So the detector starts from the ground truth and then makes the mistakes a
small VLM makes, at rates set by `DetectorConfig`:

1. **Ground truth** (`ground_truth`): every object covering at least `min_area` of the frame, with
   its side (the image third holding its pixel centroid) and distance (median depth of its pixels).
   One `np.bincount` over the instance map gives the pixel counts and centroids of all objects.
2. **Misses.** Three normalised difficulties in [0, 1], each with its own miss weight:
   small (the area falls from `small_area` towards `min_area`, on a log scale because a VLM's
   patches halve twice as the area quarters), far (the distance grows from `near_distance` to
   `far_distance`) and occluded (`occluded_fraction`), and the category's own miss rate m_c
   (the `none` rows of `data/detector_confusions.csv`: how often a CNN trained on the kit's
   frames missed the category on held-out houses, `clcot_kit.sim.perception_report`). They
   combine like independent causes: p_miss = 1 - (1 - w_s s)(1 - w_f f)(1 - w_o o)(1 - w_c m_c),
   w_c = `category_miss_rate`.
3. **Confusions.** A detection of category c is reported as c' with probability
   `confusion_rate * p(c -> c') * (1 + confusion_difficulty_gain * d)`, where p comes from
   `data/detector_confusions.csv` (absolute per-detection probabilities, measured: the
   held-out confusions of the perception-gap CNN, so look-alikes the renderer makes hard to
   tell apart are the ones mixed up) and d is the combined
   difficulty 1 - (1 - s)(1 - f)(1 - o): look-alikes are mixed up more when small, far or hidden.
   A confused detection keeps `box_id` and `true_category`, so graders can see the mistake.
4. **Side errors** (reported side moved to a neighbouring third) and **distance noise**
   (relative, Gaussian).
5. **False positives** (hallucinations): a Poisson number per frame, with `box_id` -1. Their
   categories mix a uniform draw with the object prior of the room in view (a VLM hallucinates a
   towel in a bathroom rather than a bed), and they get low confidence.
6. **Confidence.** logit = clear - slope * d - penalty (if confused or side-shifted) + noise, so
   confidence is informative (errors score lower on average) but not perfect (the noise makes the
   two distributions overlap, as real detector scores do).
7. Only the `max_detections` largest are kept: a VLM asked what it sees names a few things.

Every random choice comes from the numpy Generator passed to `detect`, drawn in a fixed order,
so the same frame, scene and seed give the same detections.

    >>> det = SimulatedDetector(DetectorConfig())
    >>> detections = det.detect(frame, scene, np.random.default_rng(0))    # doctest: +SKIP
    >>> detection_errors(detections, ground_truth(frame, scene))            # doctest: +SKIP
    {'misses': 0, 'false_positives': 0, 'confusions': 1, 'side_errors': 0, 'errors': 1, ...}
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from clcot_kit.core import layout
from clcot_kit.core.config import DEFAULT_MIN_AREA, DetectorConfig
from clcot_kit.hcot.detector_table import load_confusions, load_miss_rates
from clcot_kit.sim.camera import Frame
from clcot_kit.sim.scene import OBJECT, Scene

SIDES = ("left", "center", "right")
OCCLUDER_MARGIN = 0.05
"""Metres: a pixel hides the object only if it is this much nearer than the object's nearest
pixel, so depth rounding at the object's own edges does not count as occlusion."""


@dataclass(frozen=True)
class Detection:
    category: str
    """What the detector reports (may be a confusion)."""
    side: str
    """Reported horizontal position: `left`, `center` or `right` (image thirds)."""
    distance: float
    """Reported distance, metres (rounded to 0.1)."""
    area: float
    """Fraction of the frame the object covers (0-1), rounded to 1e-4."""
    confidence: float
    """The detector's certainty in [0, 1], rounded to 1e-3."""
    box_id: int
    """The scene box it came from; -1 for a false positive."""
    true_category: str
    """The box's real category; empty for a false positive."""
    true_side: str
    """Side from the true pixel centroid; empty for a false positive."""


# ---- measuring what the frame shows -------------------------------------------------------------
@dataclass(frozen=True)
class _Visible:
    """The objects visible in a frame (at least min_area), in instance-id order. Arrays are (K,)
    unless noted."""

    box_ids: np.ndarray
    pixels: np.ndarray
    area: np.ndarray
    """Fraction of the frame."""
    centroid: np.ndarray
    """Pixel-centroid column as a fraction of the width, in [0, 1]."""
    distance: np.ndarray
    """Median depth of the object's pixels, metres."""
    nearest: np.ndarray
    """Smallest depth of the object's pixels, metres."""
    bounds: np.ndarray
    """(K, 4) image rectangle of its pixels: row0, row1, col0, col1 (end-exclusive)."""


def _measure(frame: Frame, scene: Scene, min_area: float) -> _Visible:
    """Pixel counts, centroids, depths and rectangles of every object instance with no loop over
    objects, over the object pixels only (a fifth of a typical frame): bincounts by instance give
    counts, centroids and which rows and columns each instance touches; one sort by (instance,
    depth) gives each instance's depths in order, hence its median and nearest depth."""
    h, w = frame.instance.shape
    where = np.flatnonzero(frame.instance)  # object pixels (floor, walls and ceiling are 0)
    instance, depth = frame.instance.ravel()[where], frame.depth.ravel()[where]
    n = len(scene.boxes) + 1
    counts = np.bincount(instance, minlength=n)
    _check_instances(counts, scene)
    offset = float(depth.max(initial=0.0)) + 1.0
    keys = np.sort(instance * offset + depth)  # (instance, depth) order in one float key
    present = np.flatnonzero(counts)  # instance ids in view, ascending
    pixels = counts[present]
    starts = np.cumsum(pixels) - pixels  # where each instance's run of keys begins
    median = 0.5 * (keys[starts + (pixels - 1) // 2] + keys[starts + pixels // 2])
    keep = pixels >= min_area * h * w
    if not keep.any():
        return _Visible(*(np.zeros(0, int) for _ in range(6)), bounds=np.zeros((0, 4), int))
    ids, pixels, base = present[keep], pixels[keep], present[keep] * offset
    rows, cols = where // w, where % w
    return _Visible(
        box_ids=ids - 1,
        pixels=pixels,
        area=pixels / (h * w),
        centroid=(np.bincount(instance, weights=cols, minlength=n)[ids] / pixels + 0.5) / w,
        distance=median[keep] - base,
        nearest=keys[starts[keep]] - base,
        bounds=np.concatenate([_span(instance, rows, ids, h), _span(instance, cols, ids, w)], 1),
    )


def _span(instance: np.ndarray, index: np.ndarray, ids: np.ndarray, size: int) -> np.ndarray:
    """(K, 2) first and one-past-last row (or column) that each instance in `ids` occupies."""
    touched = np.bincount(instance * size + index, minlength=(ids.max() + 1) * size)
    touched = touched[: (ids.max() + 1) * size].reshape(-1, size)[ids] > 0  # (K, size)
    return np.stack([touched.argmax(axis=1), size - touched[:, ::-1].argmax(axis=1)], axis=1)


def _check_instances(counts: np.ndarray, scene: Scene) -> None:
    n = len(scene.boxes)
    if counts.size > n + 1:
        raise ValueError(
            f"frame shows instance id {counts.size - 1} but scene {scene.scene_id} has only "
            f"{n} boxes (ids 1-{n}): was the frame rendered from another scene?"
        )
    shown = np.flatnonzero(counts[1:]) if counts.size > 1 else np.zeros(0, np.int64)
    walls = [int(b) for b in shown if scene.boxes[b].kind != OBJECT]
    if walls:
        raise ValueError(
            f"frame shows instance ids {[b + 1 for b in walls]} which are walls in scene "
            f"{scene.scene_id} (walls carry instance 0): was it rendered from another scene?"
        )


def _side(centroid: float) -> str:
    return SIDES[min(int(centroid * 3.0), 2)]


def ground_truth(frame: Frame, scene: Scene, min_area: float = DEFAULT_MIN_AREA) -> list[Detection]:
    """Every object instance covering at least `min_area` of the frame, exactly as it is: side from
    the pixel centroid (image thirds), distance the median depth of its pixels, confidence 1.
    Sorted by area (largest first), then box_id."""
    visible = _measure(frame, scene, min_area)
    detections = []
    for k, box_id in enumerate(visible.box_ids.tolist()):
        category, side = scene.boxes[box_id].category, _side(float(visible.centroid[k]))
        distance = round(float(visible.distance[k]), 1)
        area = round(float(visible.area[k]), 4)
        detections.append(Detection(category, side, distance, area, 1.0, box_id, category, side))
    return _sorted(detections)


def _sorted(detections: list[Detection]) -> list[Detection]:
    return sorted(detections, key=lambda d: (-d.area, d.box_id, d.category, d.side, d.distance))


def occluded_fraction(frame: Frame, box_id: int) -> float:
    """How much of an object is hidden by nearer things, in [0, 1).

    Proxy: take the rectangle bounding the object's pixels, widened by half its width on either
    side (an object cut off by something beside it continues behind it), and count the pixels in
    it that show something at least OCCLUDER_MARGIN nearer than the object's nearest pixel:
    another object, or a wall edge in front. The fraction is hidden / (hidden + visible). Floor,
    walls and ceiling behind the object are farther and do not count; nor does the floor beside
    it, as floor in the object's rows lies beyond its base. (Widening up or down would count the
    floor in front, so it is not done.) A cut at the image border is not counted: the image alone
    cannot say how much lies outside, and the size term already penalises the few pixels left.
    Returns 0 for an object not in view. Cost: a few numpy operations on the rectangle."""
    inside = frame.instance == box_id + 1
    rows, cols = np.flatnonzero(inside.any(axis=1)), np.flatnonzero(inside.any(axis=0))
    if rows.size == 0:
        return 0.0
    bounds = (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1)
    nearest = float(frame.depth[inside].min())
    return _hidden_share(frame, bounds, box_id, nearest, int(inside.sum()))


def _hidden_share(frame: Frame, bounds, box_id: int, nearest: float, pixels: int) -> float:
    r0, r1, c0, c1 = (int(b) for b in bounds)
    reach = (c1 - c0) // 2
    window = (slice(r0, r1), slice(max(c0 - reach, 0), c1 + reach))
    depth, instance = frame.depth[window], frame.instance[window]
    hidden = int(np.count_nonzero((depth < nearest - OCCLUDER_MARGIN) & (instance != box_id + 1)))
    return hidden / (hidden + pixels)


def _occlusions(frame: Frame, visible: _Visible) -> np.ndarray:
    """(K,) occluded fraction of every visible object (as `occluded_fraction`)."""
    shares = np.zeros(visible.box_ids.size)
    for i, bounds in enumerate(visible.bounds.tolist()):
        box_id, nearest = int(visible.box_ids[i]), float(visible.nearest[i])
        shares[i] = _hidden_share(frame, bounds, box_id, nearest, int(visible.pixels[i]))
    return shares


# ---- the simulated detector ---------------------------------------------------------------------
class SimulatedDetector:
    """Ground truth plus a small VLM's mistakes; see the module docstring for the error model."""

    def __init__(self, cfg: DetectorConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else DetectorConfig()
        table = load_confusions(self.cfg.confusions_path)
        self._partners = {c: tuple(o for o, _ in pairs) for c, pairs in table.items()}
        self._pair_p = {c: np.array([p for _, p in pairs]) for c, pairs in table.items()}
        self._categories = tuple(layout.CATEGORIES)
        misses = load_miss_rates(self.cfg.confusions_path)
        self._category_miss = np.array([misses[c] for c in self._categories])  # (C,)
        rooms, _, prior = layout.prior_matrix()
        self._room_prior = {r: prior[i] for i, r in enumerate(rooms)}  # (C,) per room type

    def difficulty(
        self, visible_area: np.ndarray, distance: np.ndarray, occluded: np.ndarray
    ) -> np.ndarray:
        """(3, K) normalised small / far / occluded difficulties, each in [0, 1]."""
        cfg = self.cfg
        small = np.log(cfg.small_area / np.maximum(visible_area, 1e-12))
        small = np.clip(small / math.log(cfg.small_area / cfg.min_area), 0.0, 1.0)
        far = (distance - cfg.near_distance) / (cfg.far_distance - cfg.near_distance)
        return np.stack([small, np.clip(far, 0.0, 1.0), np.clip(occluded, 0.0, 1.0)])

    def miss_probability(
        self, hardness: np.ndarray, category_ids: np.ndarray | None = None
    ) -> np.ndarray:
        """(K,) chance each object goes unreported, from the (3, K) difficulties and, when
        `category_ids` (K,) are given, each category's measured miss rate."""
        weights = np.array([self.cfg.miss_small, self.cfg.miss_far, self.cfg.miss_occluded])
        kept = np.prod(1.0 - weights[:, None] * hardness, axis=0)  # (K,)
        if category_ids is not None:
            own = np.clip(self.cfg.category_miss_rate * self._category_miss[category_ids], 0, 1)
            kept = kept * (1.0 - own)
        return 1.0 - kept

    def detect(self, frame: Frame, scene: Scene, rng: np.random.Generator) -> list[Detection]:
        """What the simulated VLM reports for one frame, largest first, at most max_detections."""
        visible = _measure(frame, scene, self.cfg.min_area)
        hardness = self.difficulty(visible.area, visible.distance, _occlusions(frame, visible))
        combined = 1.0 - np.prod(1.0 - hardness, axis=0)  # (K,) overall difficulty
        k = visible.box_ids.size
        uniforms, normals = rng.random((k, 4)), rng.standard_normal((k, 2))
        category_ids = np.array([scene.boxes[b].category_id for b in visible.box_ids], np.int64)
        seen = uniforms[:, 0] >= self.miss_probability(hardness, category_ids)
        detections = [
            self._report(scene, visible, i, combined[i], uniforms[i], normals[i])
            for i in np.flatnonzero(seen)
        ]
        detections += self._false_positives(scene, visible, rng)
        return _sorted(detections)[: self.cfg.max_detections]

    def _report(
        self, scene: Scene, visible: _Visible, i: int, hard: float, u: np.ndarray, z: np.ndarray
    ) -> Detection:
        """One true object as reported: maybe confused, maybe side-shifted, noisy distance.
        u = (miss, confusion, side error, side direction) uniforms, z = (distance, confidence)."""
        cfg, box_id = self.cfg, int(visible.box_ids[i])
        true_category = scene.boxes[box_id].category
        category = self._confuse(true_category, hard, float(u[1]))
        true_side = _side(float(visible.centroid[i]))
        side = _neighbour(true_side, float(u[3])) if u[2] < cfg.side_error_rate else true_side
        distance = max(float(visible.distance[i] * (1.0 + cfg.distance_noise * z[0])), 0.1)
        wrong = category != true_category or side != true_side
        logit = cfg.confidence_clear - cfg.confidence_difficulty_slope * hard
        logit -= cfg.confidence_error_penalty * wrong
        confidence = _sigmoid(logit + cfg.confidence_noise * z[1])
        area = round(float(visible.area[i]), 4)
        return Detection(
            category, side, round(distance, 1), area, confidence, box_id, true_category, true_side
        )

    def _confuse(self, category: str, hard: float, u: float) -> str:
        p = self._pair_p[category] * self.cfg.confusion_rate
        p = p * (1.0 + self.cfg.confusion_difficulty_gain * hard)
        if p.sum() > 1.0:  # a large scale may push the total past 1: keep the proportions
            p = p / p.sum()
        index = int(np.searchsorted(np.cumsum(p), u, side="right"))
        return self._partners[category][index] if index < p.size else category

    def _false_positives(
        self, scene: Scene, visible: _Visible, rng: np.random.Generator
    ) -> list[Detection]:
        cfg = self.cfg
        n = int(rng.poisson(cfg.false_positive_rate))
        if n == 0:
            return []
        weights = self._hallucination_weights(scene, visible)
        categories = rng.choice(len(self._categories), size=n, p=weights)
        sides = rng.integers(0, 3, size=n)
        areas = rng.uniform(*cfg.false_positive_area, size=n)
        distances = rng.uniform(*cfg.false_positive_distance, size=n)
        logits = cfg.false_positive_logit + cfg.confidence_noise * rng.standard_normal(n)
        return [
            Detection(
                self._categories[c], SIDES[s], round(float(d), 1), round(float(a), 4),
                _sigmoid(float(g)), -1, "", "",
            )
            for c, s, a, d, g in zip(categories, sides, areas, distances, logits, strict=True)
        ]  # fmt: skip

    def _hallucination_weights(self, scene: Scene, visible: _Visible) -> np.ndarray:
        """(C,) category probabilities of a false positive: uniform, mixed with the object prior
        of the room that owns most of the visible object pixels (when there is one)."""
        uniform = np.full(len(self._categories), 1.0 / len(self._categories))
        room = _room_in_view(scene, visible)
        prior = self._room_prior.get(room) if room else None
        if prior is None or prior.sum() <= 0.0:
            return uniform
        mix = self.cfg.false_positive_in_context
        return (1.0 - mix) * uniform + mix * prior / prior.sum()


def _room_in_view(scene: Scene, visible: _Visible) -> str:
    """Room type holding most of the visible object pixels, or '' if none is known."""
    votes: dict[int, int] = {}
    for box_id, pixels in zip(visible.box_ids.tolist(), visible.pixels.tolist(), strict=True):
        room_id = scene.boxes[box_id].room_id
        votes[room_id] = votes.get(room_id, 0) + pixels
    best = max(votes, key=lambda r: (votes[r], -r), default=-1)
    return scene.rooms[best].room_type if 0 <= best < len(scene.rooms) else ""


def _neighbour(side: str, u: float) -> str:
    if side == "center":
        return "left" if u < 0.5 else "right"
    return "center"


def _sigmoid(logit: float) -> float:
    return round(1.0 / (1.0 + math.exp(-logit)), 3)


# ---- grading P1 ---------------------------------------------------------------------------------
def detection_errors(
    detections: list[Detection], truth: list[Detection], limit: int | None = None
) -> dict:
    """Count one frame's detection errors against its ground truth.

    misses: true objects not reported (only the `limit` largest can be missed when given: a
    detector that names six things is not wrong to leave out the seventh); false_positives:
    detections with box_id -1; confusions: reported category != true category; side_errors:
    reported side != true side. `errors` is their sum, `correct` is errors == 0, and
    `missed_box_ids` lists the misses."""
    reported = {d.box_id for d in detections if d.box_id >= 0}
    candidates = _sorted(list(truth))[:limit] if limit is not None else truth
    missed = sorted(t.box_id for t in candidates if t.box_id not in reported)
    real = [d for d in detections if d.box_id >= 0]
    counts = {
        "misses": len(missed),
        "false_positives": sum(d.box_id < 0 for d in detections),
        "confusions": sum(d.category != d.true_category for d in real),
        "side_errors": sum(d.side != d.true_side for d in real),
    }
    errors = sum(counts.values())
    return {**counts, "errors": errors, "correct": errors == 0, "missed_box_ids": missed}
