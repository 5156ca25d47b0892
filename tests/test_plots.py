"""Pictures of annotations and confidence: what each one draws (labels, colours, bars, cells)."""

from __future__ import annotations

import matplotlib.pyplot as plt  # the Agg backend: tests/conftest.py
import numpy as np
import pytest
from matplotlib.colors import to_rgba

import clcot_kit as ck
from clcot_kit.hcot import evaluate as qe
from clcot_kit.hcot import plots
from clcot_kit.hcot.detector import Detection
from clcot_kit.hcot.knowledge import PriorKnowledge


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _detection(category, true_category, side="left", true_side="left", box_id=3):
    return Detection(category=category, side=side, distance=1.0, area=0.05, confidence=0.8,
                     box_id=box_id, true_category=true_category, true_side=true_side)  # fmt: skip


def test_format_conversation_tags_and_wraps():
    text = plots.format_conversation(
        [{"from": "human", "value": "<image>\nWhat now? " + "word " * 30},
         {"from": "gpt", "value": "turn_left"}], width=40,
    )  # fmt: skip
    lines = text.splitlines()
    assert lines[0].startswith("Q: [image] What now?") and lines[-1] == "A: turn_left"
    assert all(len(line) <= 40 for line in lines) and lines[1].startswith("   ")


def test_detections_are_green_when_right_red_when_wrong_grey_when_missed():
    _, ax = plt.subplots()
    right = _detection("bed", "bed")
    confused = _detection("sofa", "bed", box_id=4)
    missed = _detection("sink", "sink", box_id=9)
    plots.plot_detections(ax, np.zeros((8, 8, 3)), [right, confused], [right, confused, missed])
    labels = {t.get_text(): t.get_bbox_patch().get_facecolor() for t in ax.texts}
    assert set(labels) == {"bed 0.80", "sofa 0.80 (bed)", "missed sink"}
    green, red, grey = (to_rgba(c, 0.8) for c in ("tab:green", "tab:red", "0.4"))
    assert labels["bed 0.80"] == green and labels["sofa 0.80 (bed)"] == red
    assert labels["missed sink"] == grey


def test_round_errors_draw_one_bar_per_source_and_round_and_skip_ungraded():
    _, ax = plt.subplots()
    errors = {"a": {"P1": 0.1, "P2": None}, "b": {"P1": 0.3, "P2": 0.5}}
    plots.plot_round_errors(ax, errors, ["P1", "P2"])
    heights = [p.get_height() for p in ax.patches]
    assert len(heights) == 4 and np.isnan(heights[1])
    assert heights[0] == pytest.approx(10) and heights[3] == pytest.approx(50)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]


def test_reliability_leaves_empty_bins_out():
    _, ax = plt.subplots()
    table = qe.reliability(np.array([0.05, 0.95, 0.95]), np.array([False, True, False]))
    plots.plot_reliability(ax, table, label="samples")
    diagonal, curve = ax.lines
    assert curve.get_xdata().tolist() == pytest.approx([0.05, 0.95])
    assert curve.get_ydata().tolist() == [0.0, 0.5]


def test_grid_writes_every_value_and_weight_curves_one_line_each():
    _, (left, right) = plt.subplots(1, 2)
    grid = np.arange(6, dtype=float).reshape(2, 3) / 10
    plots.plot_grid(left, grid, [1, 10], [0.3, 0.5, 0.7], "size")
    assert sorted(t.get_text() for t in left.texts) == [f"{v:.2f}" for v in grid.ravel()]
    colours = {t.get_text(): t.get_color() for t in left.texts}
    assert colours["0.00"] == "white" and colours["0.50"] == "black"  # magma: dark low, light high
    assert [t.get_text() for t in left.get_xticklabels()] == ["0.3", "0.5", "0.7"]
    plots.plot_weight_curves(right, [2, 10], [0.5])
    assert len(right.lines) == 2
    assert right.lines[1].get_ydata()[100] == pytest.approx(0.5)  # c = beta gives w = 0.5


def test_confidence_hist_and_knowledge_tables():
    _, ax = plt.subplots()
    c = np.array([0.1, 0.2, 0.8, 0.9])
    plots.plot_confidence_hist(ax, c, np.array([True, True, False, False]), label="wrong (P1)")
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["right", "wrong (P1)"]
    source = PriorKnowledge(ck.get_preset("tiny").knowledge)
    fig = plots.plot_knowledge_tables({"prior": source, "again": source})
    titled = [a.get_title() for a in fig.axes if a.get_title()]
    assert titled == ["prior", "again"]
