"""The simulated VLM detector on hand-made rooms whose pictures can be worked out on paper."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clcot_kit.core import layout
from clcot_kit.core.config import CameraConfig
from clcot_kit.hcot.detector import (
    Detection,
    DetectorConfig,
    SimulatedDetector,
    detection_errors,
    ground_truth,
    load_confusions,
    load_miss_rates,
    occluded_fraction,
)
from clcot_kit.sim.camera import Camera, Frame
from clcot_kit.sim.scene import Box, Room, Scene

PERFECT = DetectorConfig(
    miss_small=0.0, miss_far=0.0, miss_occluded=0.0, category_miss_rate=0.0, confusion_rate=0.0,
    side_error_rate=0.0,
    distance_noise=0.0, false_positive_rate=0.0, confidence_clear=50.0, confidence_noise=0.0,
)  # fmt: skip


def make_scene(objects, size=(6.0, 4.0)) -> Scene:
    """A walled living room [0, w] x [0, d]; `objects` are (category, x0, y0, x1, y1, z0, z1)."""
    w, d, t = size[0], size[1], 0.1
    walls = [(-t, -t, w + t, 0), (-t, d, w + t, d + t), (-t, 0, 0, d), (w, 0, w + t, d)]
    boxes = [
        Box(i, "wall", *f, 0.0, 2.5, (200, 200, 200), (200, 200, 200)) for i, f in enumerate(walls)
    ]
    for category, *geometry in objects:
        c = layout.CATEGORIES[category]
        boxes.append(
            Box(len(boxes), "object", *geometry, c.color, c.top_color, category, c.id, 0, "center")
        )
    rooms = [Room(0, "living_room", 0.0, 0.0, w, d)]
    return Scene("detector_test", 0, w, d, 2.5, rooms, [], boxes)


def render(scene: Scene, x=1.0, y=2.0, heading=0.0, size=(64, 96)) -> Frame:
    cfg = CameraConfig(height=size[0], width=size[1], fog=0.0)
    return Camera(scene, cfg).render(x, y, heading, 0.0)


# Looking along +x from (1, 2): +y is to the left. Three low boxes 2 m ahead, one per third.
THREE = [
    ("sofa", 3.0, 2.6, 3.4, 3.4, 0.0, 0.5),  # box 4, left
    ("chair", 3.0, 1.8, 3.4, 2.2, 0.0, 0.5),  # box 5, centre
    ("table", 3.0, 0.6, 3.4, 1.4, 0.0, 0.5),  # box 6, right
]


def test_ground_truth_names_the_visible_boxes_with_their_sides_and_distances():
    scene = make_scene(THREE)
    frame = render(scene)
    truth = ground_truth(frame, scene)
    assert {(d.box_id, d.category, d.side) for d in truth} == {
        (4, "sofa", "left"), (5, "chair", "center"), (6, "table", "right"),
    }  # fmt: skip
    for d in truth:
        pixels = frame.instance == d.box_id + 1
        assert d.area == round(pixels.mean(), 4)
        assert d.distance == round(float(np.median(frame.depth[pixels])), 1)
        assert 1.9 <= d.distance <= 2.5  # front faces 2 m ahead, tops up to 2.4 m
        assert d.confidence == 1.0 and d.true_category == d.category and d.true_side == d.side
    assert [d.area for d in truth] == sorted((d.area for d in truth), reverse=True)
    assert truth[-1].box_id == 5  # the narrow chair is the smallest


def test_min_area_drops_tiny_objects_and_empty_frames_give_nothing():
    scene = make_scene(THREE)
    frame = render(scene)
    areas = {d.box_id: d.area for d in ground_truth(frame, scene)}
    threshold = (areas[5] + min(areas[4], areas[6])) / 2
    assert {d.box_id for d in ground_truth(frame, scene, min_area=threshold)} == {4, 6}
    empty = render(scene, heading=np.pi)  # facing the bare west wall
    assert ground_truth(empty, scene) == []
    assert SimulatedDetector(PERFECT).detect(empty, scene, np.random.default_rng(0)) == []


def test_a_perfect_config_returns_the_ground_truth():
    scene = make_scene(THREE)
    for heading in (0.0, 0.3, -0.3):
        frame = render(scene, heading=heading)
        detected = SimulatedDetector(PERFECT).detect(frame, scene, np.random.default_rng(1))
        assert detected == ground_truth(frame, scene)
        assert detection_errors(detected, ground_truth(frame, scene))["correct"]


def miss_rate(scene: Scene, frame: Frame, cfg: DetectorConfig, trials=600) -> float:
    detector, rng = SimulatedDetector(cfg), np.random.default_rng(7)
    truth = ground_truth(frame, scene, cfg.min_area)
    assert len(truth) == 1
    misses = [
        detection_errors(detector.detect(frame, scene, rng), truth)["misses"] for _ in range(trials)
    ]
    return float(np.mean(misses))


def test_misses_rise_as_objects_get_smaller_and_farther():
    cfg = dataclasses.replace(PERFECT, miss_small=0.6, miss_far=0.3)
    rates = []
    for x in (2.0, 4.5, 6.5):  # the same stool 1, 3.5 and 5 m ahead (3.5%, 0.5%, 0.3% of frame)
        scene = make_scene([("stool", x, 1.85, x + 0.3, 2.15, 0.0, 0.45)], size=(7.5, 4.0))
        rates.append(miss_rate(scene, render(scene), cfg))
    assert rates[0] < 0.02  # near and large: seen every time
    assert rates[0] + 0.15 < rates[1] < rates[2] - 0.15


def test_misses_rise_with_occlusion():
    table = ("table", 2.0, 1.5, 2.4, 2.3, 0.0, 0.9)  # box 4, 1 m ahead, in front of box 5
    sofa = ("sofa", 3.5, 1.8, 4.3, 3.2, 0.0, 0.6)  # its right part hides behind the table
    scene = make_scene([table, sofa])
    frame = render(scene)
    hidden = occluded_fraction(frame, 5)
    assert 0.2 < hidden < 0.8
    assert occluded_fraction(frame, 4) == 0.0  # nothing is in front of the table
    assert occluded_fraction(frame, 99) == 0.0  # not in view
    cfg = dataclasses.replace(PERFECT, miss_occluded=0.8)
    detector, rng = SimulatedDetector(cfg), np.random.default_rng(3)
    seen = [{d.box_id for d in detector.detect(frame, scene, rng)} for _ in range(400)]
    assert np.mean([4 not in s for s in seen]) == 0.0
    assert np.mean([5 not in s for s in seen]) == pytest.approx(0.8 * hidden, abs=0.08)


LOOKALIKES = "category,confused_with,probability\nsofa,seating,0.1\nsofa,bed,0.05\n"
LOOKALIKES += "chair,stool,0.1\ntable,counter,0.1\nchair,none,0.5\n"


def test_confusions_only_go_to_listed_partners(tmp_path):
    scene = make_scene(THREE)
    frame = render(scene)
    path = tmp_path / "confusions.csv"
    path.write_text(LOOKALIKES)
    table = load_confusions(path)
    cfg = dataclasses.replace(PERFECT, confusion_rate=4.0, confusions_path=str(path))
    detector = SimulatedDetector(cfg)
    rng = np.random.default_rng(5)
    confused = 0
    for _ in range(200):
        for d in detector.detect(frame, scene, rng):
            partners = {other for other, _ in table[d.true_category]}
            assert d.category == d.true_category or d.category in partners
            assert d.true_category == scene.boxes[d.box_id].category  # keeps box and truth
            confused += d.category != d.true_category
    assert confused > 100  # the high rate really confuses


def test_false_positives_are_marked_and_less_confident():
    scene = make_scene(THREE)
    frame = render(scene)
    cfg = dataclasses.replace(PERFECT, false_positive_rate=2.0, confidence_clear=2.5)
    detector, rng = (
        SimulatedDetector(dataclasses.replace(cfg, confidence_noise=0.7)),
        np.random.default_rng(2),
    )
    fake, real = [], []
    for _ in range(300):
        for d in detector.detect(frame, scene, rng):
            (fake if d.box_id == -1 else real).append(d)
    assert len(fake) > 200
    assert all(d.true_category == "" and d.true_side == "" for d in fake)
    assert all(d.category in layout.CATEGORIES and 0.0 <= d.confidence <= 1.0 for d in fake)
    assert np.mean([d.confidence for d in fake]) < np.mean([d.confidence for d in real]) - 0.2
    assert all(len(detector.detect(frame, scene, rng)) <= cfg.max_detections for _ in range(50))


def test_default_errors_get_lower_confidence_with_overlap():
    scene = make_scene(THREE)
    frame = render(scene)
    cfg = dataclasses.replace(DetectorConfig(), confusion_rate=3.0, side_error_rate=0.2)
    detector, rng = SimulatedDetector(cfg), np.random.default_rng(4)
    right, wrong = [], []
    for _ in range(300):
        for d in detector.detect(frame, scene, rng):
            ok = d.box_id >= 0 and d.category == d.true_category and d.side == d.true_side
            (right if ok else wrong).append(d.confidence)
    assert np.mean(wrong) < np.mean(right) - 0.1
    assert max(wrong) > np.median(right)  # informative, not perfect


def test_same_seed_same_detections():
    scene = make_scene(THREE)
    frames = [render(scene, heading=h) for h in (0.0, 0.2, -0.2)]
    noisy = dataclasses.replace(DetectorConfig(), false_positive_rate=0.5, confusion_rate=2.0)
    detector = SimulatedDetector(noisy)

    def run(seed):
        rng = np.random.default_rng(seed)
        return [detector.detect(f, scene, rng) for f in frames for _ in range(20)]

    assert run(11) == run(11)
    assert run(11) != run(12)


def test_detection_errors_counts_each_kind():
    truth = [
        Detection("sofa", "left", 2.0, 0.1, 1.0, 4, "sofa", "left"),
        Detection("chair", "center", 2.0, 0.05, 1.0, 5, "chair", "center"),
        Detection("table", "right", 2.0, 0.01, 1.0, 6, "table", "right"),
    ]
    reported = [
        Detection("seating", "left", 2.1, 0.1, 0.6, 4, "sofa", "left"),  # confusion
        Detection("chair", "left", 1.8, 0.05, 0.7, 5, "chair", "center"),  # side error
        Detection("towel", "right", 3.0, 0.005, 0.4, -1, "", ""),  # false positive
    ]
    errors = detection_errors(reported, truth)
    assert errors == {
        "misses": 1, "false_positives": 1, "confusions": 1, "side_errors": 1, "errors": 4,
        "correct": False, "missed_box_ids": [6],
    }  # fmt: skip
    assert detection_errors(reported, truth, limit=2)["misses"] == 0  # table is 3rd largest
    assert detection_errors(truth, truth)["correct"]


def test_the_confusion_table_loads_every_category():
    table, misses = load_confusions(), load_miss_rates()
    assert set(table) == set(layout.CATEGORIES) == set(misses)
    assert all(other in layout.CATEGORIES for pairs in table.values() for other, _ in pairs)
    assert all(sum(p for _, p in table[c]) + misses[c] <= 1.0 for c in table)
    assert sum(misses.values()) > 0  # measured by benchmarks/perception_gap.py: some misses
    text = (layout.DATA_DIR / "detector_confusions.csv").read_text()
    assert text.startswith("# Measured by benchmarks/perception_gap.py")


def test_a_category_miss_rate_row_misses_that_category(tmp_path):
    path = tmp_path / "confusions.csv"
    path.write_text(LOOKALIKES)
    assert load_miss_rates(path)["chair"] == 0.5 and load_miss_rates(path)["sofa"] == 0.0
    assert dict(load_confusions(path)["chair"]) == {"stool": 0.1}  # `none` is not a partner
    scene = make_scene(THREE)
    frame = render(scene)
    for scale, expected in ((1.0, 0.5), (0.5, 0.25), (0.0, 0.0)):
        cfg = dataclasses.replace(PERFECT, category_miss_rate=scale, confusions_path=str(path))
        detector, rng = SimulatedDetector(cfg), np.random.default_rng(9)
        seen = [{d.box_id for d in detector.detect(frame, scene, rng)} for _ in range(400)]
        assert np.mean([5 not in s for s in seen]) == pytest.approx(expected, abs=0.07)  # chair
        assert np.mean([4 not in s for s in seen]) == 0.0  # the sofa has no miss row


@pytest.mark.parametrize(
    "line, field, message",
    [
        ("chair,sofaa,0.1", "confused_with", "unknown value 'sofaa'; allowed: chair, table"),
        ("chiar,sofa,0.1", "category", "allowed: chair"),
        ("chair,sofa,1.5", "probability", "not a probability"),
        ("chair,chair,0.1", "confused_with", "cannot be confused with itself"),
        ("chair,none,0.95", "probability", "sum to"),
        ("chair,nothing,0.1", "confused_with", "clothes, none"),
        ("chair,stool,0.1", "confused_with", "duplicate"),
        ("chair,sofa,0.95", "probability", "sum to"),
    ],
)
def test_a_malformed_confusions_file_names_file_line_and_field(tmp_path, line, field, message):
    path = tmp_path / "confusions.csv"
    path.write_text("# a comment\ncategory,confused_with,probability\nchair,stool,0.1\n" + line)
    with pytest.raises(ValueError) as info:
        load_confusions(path)
    text = str(info.value)
    assert str(path) in text and "line 4" in text and f"field '{field}'" in text
    assert message in text


def test_bad_header_and_foreign_frames_are_rejected(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("category,partner,probability\n")
    with pytest.raises(ValueError, match="line 1: header must be category,confused_with"):
        load_confusions(path)
    scene = make_scene(THREE)
    frame = render(scene)
    smaller = make_scene(THREE[:1])  # box 5 and 6 do not exist there
    with pytest.raises(ValueError, match="another scene"):
        ground_truth(frame, smaller)
    with pytest.raises(ValueError, match="miss_small"):
        DetectorConfig(miss_small=1.5)
    with pytest.raises(ValueError, match="min_area < small_area"):
        DetectorConfig(min_area=0.05)
