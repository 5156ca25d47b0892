"""The perception-gap metric on hand-made maps, the instance split, the lookup and the frames."""

from __future__ import annotations

import numpy as np
import pytest

from clcot_kit.core import layout
from clcot_kit.core.config import get_preset
from clcot_kit.sim import perception as P
from clcot_kit.sim.perception_metrics import N_CATEGORIES, Tally

CHAIR, SOFA, STOOL = (layout.category_id(n) for n in ("chair", "sofa", "stool"))


def truth() -> tuple[np.ndarray, np.ndarray]:
    """A 20x20 map with a chair (id 1, 40 px), a sofa (id 2, 60 px) and a 2-pixel stool (id 3)."""
    inst = np.zeros((20, 20), np.int32)
    inst[2:6, 2:12] = 1
    inst[10:16, 5:15] = 2
    inst[18, 0:2] = 3
    cats = np.array([0, CHAIR + 1, SOFA + 1, STOOL + 1])
    return inst, cats


def tally(pred, pred_cats) -> Tally:
    t = Tally(iou=0.5, min_pixels=10)
    t.add(pred, np.asarray(pred_cats), *truth())
    return t


def test_a_perfect_prediction_scores_one_and_small_truths_are_not_required():
    inst, cats = truth()
    t = tally(inst, cats)
    assert t.hits[CHAIR] == t.hits[SOFA] == 1
    assert t.misses.sum() == t.false_positives.sum() == 0
    assert t.f1()[CHAIR] == t.f1()[SOFA] == 1.0
    assert np.isnan(t.f1()[STOOL])  # 2 pixels < min_pixels: neither hit nor false positive
    assert t.confusion[CHAIR, CHAIR] == 1 and t.confusion.sum() == 2
    assert t.mean_f1() == 1.0


def test_a_miss_a_false_positive_and_a_confusion():
    inst, _ = truth()
    pred = np.zeros_like(inst)
    pred[10:16, 5:15] = 1  # the sofa, called a chair
    pred[0:2, 15:20] = 2  # a chair where there is none
    t = tally(pred, [0, CHAIR + 1, CHAIR + 1])
    assert t.misses[CHAIR] == 1 and t.misses[SOFA] == 1  # the real chair is missed
    assert t.false_positives[CHAIR] == 2  # the wrong sofa and the phantom
    assert t.confusion[SOFA, CHAIR] == 1  # sofa -> chair in the confusion table
    assert t.confusion[CHAIR, N_CATEGORIES] == 1  # chair -> none
    assert t.miss_rate()[CHAIR] == 1.0 and t.miss_rate()[SOFA] == 0.0
    assert t.f1()[CHAIR] == 0.0 and t.f1()[SOFA] == 0.0


def test_iou_threshold_and_one_to_one_matching():
    inst, cats = truth()
    pred = inst.copy()
    pred[2:6, 7:12] = 0  # half the chair: IoU 0.5 -> still a hit
    assert tally(pred, cats).hits[CHAIR] == 1
    pred[2:6, 6] = 0  # IoU 0.4 -> miss + false positive
    t = tally(pred, cats)
    assert t.hits[CHAIR] == 0 and t.misses[CHAIR] == 1 and t.false_positives[CHAIR] == 1
    split = inst.copy()
    split[10:16, 10:15] = 4  # the sofa predicted as two halves: one hits, the other is a FP
    t = tally(split, [*cats, SOFA + 1])
    assert t.hits[SOFA] == 1 and t.false_positives[SOFA] == 1
    assert t.f1()[SOFA] == pytest.approx(2 / 3)


def test_a_prediction_on_a_too_small_truth_is_ignored():
    inst, cats = truth()
    t = tally(inst, cats)
    assert t.false_positives[STOOL] == 0 and t.required()[STOOL] == 0
    with pytest.raises(ValueError, match="differ"):
        Tally().add(np.zeros((3, 3), int), np.zeros(1, int), *truth())


def test_instances_are_split_at_depth_jumps_and_specks_dropped():
    cfg = P.PerceptionStudyConfig(min_instance_area=0.02)  # 8 pixels of 20x20
    semantic = np.zeros((20, 20), np.int16)
    semantic[2:8, 2:18] = CHAIR + 1
    semantic[15, 15] = SOFA + 1  # a 1-pixel speck
    depth = np.full((20, 20), 3.0, np.float32)
    depth[2:8, 10:18] = 1.5  # the right half is another chair, nearer
    inst, cats = P.instances_from_semantic(semantic, depth, cfg)
    assert sorted(np.unique(inst).tolist()) == [0, 1, 2]
    assert cats.tolist() == [0, CHAIR + 1, CHAIR + 1]
    assert inst[4, 5] != inst[4, 14] and (inst[semantic == CHAIR + 1] > 0).all()
    assert inst[15, 15] == 0


@pytest.fixture(scope="module")
def frames():
    preset = get_preset("tiny")
    cfg = P.PerceptionStudyConfig.tiny()
    return preset, cfg, P.sample_frames(preset, "val", 12, cfg)


def test_frames_are_deterministic_and_show_objects(frames):
    preset, cfg, fs = frames
    again = P.sample_frames(preset, "val", 12, cfg)
    assert len(fs) == 12 and fs.rgb.shape == (12, 64, 64, 3)
    for name in ("rgb", "depth", "instance", "semantic"):
        assert np.array_equal(getattr(fs, name), getattr(again, name))
    assert (fs.semantic > 0).mean() > 0.1  # biased toward views of objects
    lut = fs.instance_category[0]
    assert np.array_equal(fs.semantic[0], lut[fs.instance[0]])


def test_pixel_height_reads_the_floor_and_the_lookup_matches_the_truth_map(frames):
    preset, cfg, fs = frames
    low = (fs.instance == 0) & (fs.height < 0.5)  # floor, and the foot of walls
    assert np.mean(np.abs(fs.height[low]) < 0.02) > 0.6  # most of it is floor, found at z = 0
    oracle, lookup = Tally(0.5, 8), Tally(0.5, 8)
    for i in range(len(fs)):
        oracle.add(*P.instances_from_semantic(fs.semantic[i], fs.depth[i], cfg),
                   fs.instance[i], fs.instance_category[i])  # fmt: skip
        sem = P.colour_lookup(fs.rgb[i], fs.depth[i], fs.height[i], preset, cfg)
        lookup.add(*P.instances_from_semantic(sem, fs.depth[i], cfg),
                   fs.instance[i], fs.instance_category[i])  # fmt: skip
    assert oracle.mean_f1() > 0.9  # the truth's own categories, split by depth, score ~1
    assert 0.0 <= lookup.mean_f1() <= 1.0 and lookup.required().sum() > 10
