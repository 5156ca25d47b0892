"""The perception-gap CNN: deterministic training that beats a trivial baseline on a tiny set,
and the report's tables and detector calibration file."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clcot_kit.core.config import get_preset
from clcot_kit.hcot.detector import load_confusions, load_miss_rates
from clcot_kit.sim import perception as P
from clcot_kit.sim import perception_report as R

pytest.importorskip("torch")


@pytest.fixture(scope="module")
def study():
    preset = get_preset("tiny")
    cfg = dataclasses.replace(
        P.PerceptionStudyConfig.tiny(), train_frames=48, val_frames=16,
        cnn=P.CnnConfig(width=8, levels=3, downsample=1, steps=40, batch=8, crop=32, lr=1e-2),
    )  # fmt: skip
    train = P.sample_frames(preset, "train", cfg.train_frames, cfg)
    return preset, cfg, train


def test_training_is_deterministic_and_beats_always_background(study):
    from clcot_kit.sim import perception_cnn as C

    preset, cfg, train = study
    model, losses = C.train_cnn(train, preset, cfg.cnn, seed=0)
    _, again = C.train_cnn(train, preset, cfg.cnn, seed=0)
    assert losses == again  # same frames and seed -> same loss curve, step for step
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])
    predicted = C.predict_semantic(model, train, preset, cfg.cnn, cfg.depth_edge)
    assert predicted.shape == train.semantic.shape and predicted.dtype == np.int16
    object_pixels = train.semantic > 0
    # always-background labels no object pixel; the net labels a good share of them right
    assert (predicted[object_pixels] == train.semantic[object_pixels]).mean() > 0.3


def test_shrunk_four_level_net_predicts_at_frame_resolution(study):
    from clcot_kit.sim import perception_cnn as C

    preset, cfg, train = study
    cnn = dataclasses.replace(cfg.cnn, levels=4, downsample=2, steps=3)
    model, losses = C.train_cnn(train, preset, cnn, seed=1)
    assert len(losses) == 3
    predicted = C.predict_semantic(model, train, preset, cnn, cfg.depth_edge)
    assert predicted.shape == train.semantic.shape  # logits upsampled back to 64x64


def test_class_weights_favour_rare_categories():
    from clcot_kit.sim import perception_cnn as C

    semantic = np.zeros((1, 10, 10), np.int16)
    semantic[0, :4] = 1  # chair: 40 pixels
    semantic[0, 4, :1] = 2  # table: 10 times rarer
    weight = C.class_weights(semantic, P.CnnConfig(class_balance=0.5, background_weight=0.3))
    assert weight[0] == pytest.approx(0.3)
    assert weight[2] / weight[1] == pytest.approx(40**0.5)
    assert weight[3] == C.MAX_CLASS_WEIGHT  # absent: capped
    flat = C.class_weights(semantic, P.CnnConfig(class_balance=0.0))
    assert flat[1] == flat[2] == 1.0


def test_region_vote_gives_each_depth_region_one_category():
    from clcot_kit.sim import perception_cnn as C

    probs = np.zeros((C.N_CLASSES, 6, 8), np.float32)
    probs[0] = 1.0
    probs[:, 1:5, 1:7] = 0.0
    probs[1, 1:5, 1:7] = 0.6  # chair leads on most of the object...
    probs[12, 1:5, 1:7] = 0.4
    probs[1, 1:5, 1:3], probs[12, 1:5, 1:3] = 0.3, 0.7  # ...stool on its left third
    depth = np.full((6, 8), 3.0, np.float32)
    depth[1:5, 1:7] = 1.5
    labels = C.region_vote(probs, depth, 0.12)
    assert (labels[1:5, 1:7] == 1).all() and labels[0].sum() == 0
    depth[1:5, 4:7] = 1.0  # a depth jump splits it: the right part is its own region
    labels = C.region_vote(probs, depth, 0.12)
    # the cut column joins the nearer right part; the left part votes stool on its own
    assert (labels[1:5, 3:7] == 1).all() and (labels[1:5, 1:3] == 12).all()


def test_confusion_rows_and_file_follow_the_tally(tmp_path):
    tally = R.Tally(0.5, 1)
    chair, stool = 0, 11
    tally.confusion[chair, chair] = 8
    tally.confusion[chair, stool] = 1
    tally.confusion[chair, -1] = 1  # one chair missed
    tally.confusion[stool, stool] = 1000
    tally.confusion[stool, chair] = 1  # 0.1%: below the floor, left out
    rows = R.confusion_table_rows(tally)
    assert rows == [("chair", "none", 0.1), ("chair", "stool", 0.1)]
    path = R.write_confusions(tally, tmp_path / "confusions.csv", source="a test")
    text = path.read_text()
    assert text.startswith("# Measured by a test on ")
    assert dict(load_confusions(path)["chair"]) == {"stool": 0.1}
    assert load_miss_rates(path)["chair"] == 0.1 and load_miss_rates(path)["sofa"] == 0.0
