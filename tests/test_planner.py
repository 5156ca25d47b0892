"""The L2 planner: the rule's order, and hallucinations at the configured rate."""

from __future__ import annotations

import numpy as np

from clcot_kit.core.config import PlannerConfig
from clcot_kit.hcot.detector import Detection
from clcot_kit.hcot.planner import depth_ahead, suggest, truthful_suggestion

CFG = PlannerConfig()


def _det(category: str, side: str = "center", distance: float = 2.0, area: float = 0.05):
    return Detection(category, side, distance, area, 0.9, 1, category, side)


def test_rule_order():
    rel = {"cushion": 0.8, "sink": 0.1}
    plan = lambda dets, plausible=True, ahead=3.0: truthful_suggestion(  # noqa: E731
        dets, "sofa", rel, plausible, ahead, CFG
    )
    assert plan([_det("sofa", "center", 0.6)]).kind == "stop"
    assert plan([_det("sofa", "left", 0.6)]).kind == "stop"  # close counts on any side
    assert plan([_det("sofa", "left", 2.6)]).key() == ("approach_target", "left", "")
    assert plan([_det("sofa", "center", 3.0)]).key() == ("approach_target", "center", "")
    assert plan([_det("sink", "left"), _det("cushion", "right")]).key() == (
        "approach_object",
        "right",
        "cushion",
    )
    assert plan([_det("sink")], ahead=0.3).kind == "turn_around"
    assert plan([_det("sink")]).kind == "explore_room"
    assert plan([], plausible=False).kind == "explore_another_room"


def test_hallucination_rate_is_respected_and_changes_the_kind():
    cfg = PlannerConfig(hallucination_rate=0.25)
    rng = np.random.default_rng(0)
    out = [suggest([], "bed", {}, True, 3.0, cfg, rng) for _ in range(4000)]
    share = np.mean([s.hallucinated for s in out])
    assert abs(share - 0.25) < 0.03
    assert all(s.kind != "explore_room" for s in out if s.hallucinated)
    assert all(s.kind == "explore_room" for s in out if not s.hallucinated)
    objects = {s.obj for s in out if s.kind == "approach_object"}
    assert objects and "bed" not in objects


def test_zero_rate_never_hallucinates_and_draws_the_same_numbers():
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    for _ in range(50):
        suggest([], "bed", {}, True, 3.0, PlannerConfig(hallucination_rate=0.0), a)
        suggest([], "bed", {}, True, 3.0, PlannerConfig(hallucination_rate=1.0), b)
    assert a.random() == b.random()  # the rate does not shift the random stream


def test_depth_ahead_reads_the_middle_of_the_image():
    depth = np.full((20, 20), 5.0, np.float32)
    depth[8:12, 8:12] = 0.4
    assert depth_ahead(depth) == np.float32(0.4)
