"""Closed-loop confidence: alignment table, c in [0, 1], and the paper's weight at known points."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from clcot_kit.core.config import ConfidenceConfig
from clcot_kit.hcot.confidence import alignment, confidence, detection_certainty, weight
from clcot_kit.sim.env import LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT

CFG = ConfidenceConfig()


def test_alignment_of_an_approach_depends_on_the_side():
    left = {"kind": "approach_object", "side": "left", "obj": "sofa"}
    assert alignment(left, TURN_LEFT) == "agree"
    assert alignment(left, MOVE_FORWARD) == "compatible"
    assert alignment(left, TURN_RIGHT) == "contradict"
    assert alignment(left, STOP) == "contradict"
    ahead = {"kind": "approach_target", "side": "center"}
    assert alignment(ahead, MOVE_FORWARD) == "agree"
    assert alignment(ahead, STOP) == "compatible"


def test_alignment_of_kinds_without_a_side():
    assert alignment({"kind": "stop"}, STOP) == "agree"
    assert alignment({"kind": "stop"}, MOVE_FORWARD) == "compatible"  # one step closer
    assert alignment({"kind": "stop"}, TURN_LEFT) == "contradict"
    assert alignment({"kind": "turn_around"}, TURN_RIGHT) == "agree"
    assert alignment({"kind": "explore_another_room"}, LOOK_UP) == "contradict"
    assert alignment(None, MOVE_FORWARD) == "contradict"  # nothing parsed: nothing to align


def test_confidence_stays_in_unit_interval_and_falls_on_contradiction():
    for certainty, cfg_weight in itertools.product(np.linspace(0, 1, 11), (0.0, 0.4, 1.0)):
        cfg = ConfidenceConfig(detection_weight=cfg_weight)
        values = [
            confidence(float(certainty), a, cfg) for a in ("agree", "compatible", "contradict")
        ]
        assert all(0.0 <= v <= 1.0 for v in values)
        assert values[0] >= values[1] >= values[2]
        if cfg_weight < 1:
            assert values[0] > values[2]
    assert confidence(0.9, "agree", CFG) == pytest.approx(0.95)
    assert confidence(0.9, "compatible", CFG) == pytest.approx(0.7)
    assert confidence(0.9, "contradict", CFG) == pytest.approx(0.45)


def test_detection_certainty_is_the_lowest_or_the_empty_view_value():
    assert detection_certainty([0.9, 0.5], CFG) == pytest.approx(0.5)  # the weakest link
    assert detection_certainty([], CFG) == CFG.empty_view_certainty


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="allowed values: agree, compatible, contradict"):
        confidence(0.5, "maybe", CFG)
    with pytest.raises(ValueError, match="not in"):
        confidence(1.5, "agree", CFG)
    with pytest.raises(ValueError, match="action 9"):
        alignment({"kind": "stop"}, 9)


def test_weight_at_known_points():
    assert weight(0.5, 10, 0.5) == 0.5
    assert weight(0.7, 10, 0.5) == pytest.approx(1 / (1 + math.exp(-2)))  # 0.8808
    assert weight(0.3, 10, 0.5) == pytest.approx(0.1192, abs=1e-4)
    assert weight(1.0, 10, 0.5) == pytest.approx(0.99331, abs=1e-5)
    assert weight(0.0, 1, 0.0) == 0.5
    c = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(weight(c, 10, 0.5), [1 / (1 + math.e**5), 0.5, 1 / (1 + math.e**-5)])
    assert np.all(np.diff(weight(np.linspace(0, 1, 50), 4.0, 0.3)) > 0)  # increasing in c
    assert weight(0.0, 1000, 1.0) == 0.0 and weight(1.0, 1000, 0.0) == 1.0  # no overflow
