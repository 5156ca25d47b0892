"""Pictures of annotations and of closed-loop confidence (notebooks 03 and 04).

matplotlib is imported inside the functions, so importing this module stays cheap.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence

import numpy as np

from clcot_kit.hcot.confidence import weight
from clcot_kit.hcot.detector import Detection
from clcot_kit.hcot.knowledge import KnowledgeSource, room_object_table

SIDE_X = {"left": 1 / 6, "center": 0.5, "right": 5 / 6}


def format_conversation(conversation: list[dict], width: int = 96) -> str:
    """A conversation as readable text: `Q:` / `A:` lines, wrapped."""
    lines = []
    for turn in conversation:
        tag = "Q:" if turn["from"] == "human" else "A:"
        text = turn["value"].replace("<image>\n", "[image] ")
        lines.append(textwrap.fill(text, width, initial_indent=f"{tag} ", subsequent_indent="   "))
    return "\n".join(lines)


def plot_detections(ax, rgb: np.ndarray, detections: Sequence[Detection], truth=(), title=""):
    """The frame with each detection's label at its reported side: green if right, red if wrong
    (confused, wrong side or hallucinated); true objects the detector missed in grey."""
    ax.imshow(rgb)
    h, w = rgb.shape[:2]
    for k, d in enumerate(detections):
        right = d.box_id >= 0 and d.category == d.true_category and d.side == d.true_side
        label = f"{d.category} {d.confidence:.2f}" + (
            "" if right else f" ({d.true_category or 'none'})"
        )
        ax.text(SIDE_X[d.side] * w, (0.1 + 0.09 * k) * h, label, ha="center", fontsize=7,
                color="white", bbox={"facecolor": "tab:green" if right else "tab:red", "alpha": 0.8,
                                     "pad": 1.5, "edgecolor": "none"})  # fmt: skip
    reported = {d.box_id for d in detections}
    missed = [t for t in truth if t.box_id not in reported]
    for k, t in enumerate(missed):
        ax.text(SIDE_X[t.side] * w, (0.92 - 0.09 * k) * h, f"missed {t.category}", ha="center",
                fontsize=7, color="white", bbox={"facecolor": "0.4", "alpha": 0.8, "pad": 1.5,
                                                  "edgecolor": "none"})  # fmt: skip
    ax.set_title(title, fontsize=9)
    ax.axis("off")


def plot_knowledge_tables(sources: dict[str, KnowledgeSource], fig=None):
    """One heat map per source: P(target found in a room of this type), rooms x categories."""
    import matplotlib.pyplot as plt

    fig = fig or plt.figure(figsize=(4.6 * len(sources) + 1.4, 4.6))
    # one room axis for all: room names written once, on the left, never over a neighbour's map
    axes = fig.subplots(1, len(sources), squeeze=False, sharey=True)[0]
    for ax, (name, source) in zip(axes, sources.items(), strict=True):
        rooms, cats, table = room_object_table(source)
        image = ax.imshow(table, vmin=0, vmax=1, cmap="viridis", aspect="auto")
        ax.set_xticks(range(len(cats)), cats, rotation=90, fontsize=7)
        ax.set_yticks(range(len(rooms)), rooms, fontsize=8)
        ax.set_title(name, fontsize=10)
    fig.colorbar(image, ax=list(axes), shrink=0.8, label="P(target in room)")
    return fig


def plot_round_errors(ax, errors: dict[str, dict[str, float | None]], rounds: Sequence[str]):
    """Grouped bars: error rate per round, one bar per source (or run)."""
    width = 0.8 / len(errors)
    for k, (name, per_round) in enumerate(errors.items()):
        values = [np.nan if per_round[r] is None else 100 * per_round[r] for r in rounds]
        ax.bar(np.arange(len(rounds)) + (k - (len(errors) - 1) / 2) * width, values, width,
               label=name)  # fmt: skip
    ax.set_xticks(range(len(rounds)), rounds)
    ax.set_ylabel("wrong answers (%)")
    ax.legend(fontsize=8)


def plot_confidence_hist(ax, confidence: np.ndarray, wrong: np.ndarray, label: str = "wrong"):
    """Overlaid histograms of c for the right and the wrong samples (`wrong` a boolean mask)."""
    bins = np.linspace(0, 1, 26)
    ax.hist(confidence[~wrong], bins, alpha=0.6, label="right", color="tab:green")
    ax.hist(confidence[wrong], bins, alpha=0.6, label=label, color="tab:red")
    ax.set_xlabel("confidence c")
    ax.set_ylabel("samples")
    ax.legend(fontsize=8)


def plot_reliability(ax, table: dict[str, np.ndarray], label: str = ""):
    """A reliability diagram from `evaluate.reliability`: share right against mean c per
    non-empty bin, beside the diagonal a calibrated score would lie on."""
    used = table["count"] > 0
    ax.plot([0, 1], [0, 1], "k--", lw=1, label="calibrated")
    ax.plot(table["confidence"][used], table["correct"][used], "o-", label=label or "samples")
    ax.set_xlabel("mean confidence in bin")
    ax.set_ylabel("share of right samples")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)


def plot_weight_curves(ax, alphas: Sequence[float], betas: Sequence[float]):
    """The loss weight w(c) of every (alpha, beta) pair, one line each."""
    c = np.linspace(0, 1, 201)
    for a in alphas:
        for b in betas:
            ax.plot(c, weight(c, a, b), label=f"α={a:g}, β={b:g}")
    ax.set_xlabel("confidence c")
    ax.set_ylabel("loss weight w")
    ax.legend(fontsize=7)


def plot_grid(ax, grid: np.ndarray, alphas, betas, label: str, fmt: str = "{:.2f}"):
    """A heat map of an (alphas x betas) grid with the values written in."""
    image = ax.imshow(grid, origin="lower", aspect="auto", cmap="magma")
    ax.set_xticks(range(len(betas)), [f"{b:g}" for b in betas])
    ax.set_yticks(range(len(alphas)), [f"{a:g}" for a in alphas])
    ax.set_xlabel("β")
    ax.set_ylabel("α")
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            # dark text on light cells and light on dark ones: read from the cell's own colour
            r, g, b, _ = image.cmap(image.norm(grid[i, j]))
            light_cell = 0.299 * r + 0.587 * g + 0.114 * b > 0.5
            ax.text(j, i, fmt.format(grid[i, j]), ha="center", va="center", fontsize=8,
                    color="black" if light_cell else "white")  # fmt: skip
    ax.set_title(label, fontsize=9)
    return image
