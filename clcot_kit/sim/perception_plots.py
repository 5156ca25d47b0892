"""Plots of the perception-gap study (notebook 01): F1 per category for both detectors, and a
few val frames with their true and predicted category maps side by side."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from clcot_kit.core import layout

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from clcot_kit.sim.perception_report import StudyResult


def plot_f1(result: StudyResult) -> Figure:
    """Grouped bars: instance F1 of the lookup and the CNN per category (held-out val frames),
    with the issue's goal lines (lookup < 0.6, CNN >= 0.8)."""
    import matplotlib.pyplot as plt

    names = list(layout.CATEGORIES)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(12, 3.6))
    for offset, tally, label in ((-0.2, result.lookup, "colour lookup"), (0.2, result.cnn, "CNN")):
        f1 = np.nan_to_num(tally.f1(), nan=0.0)
        ax.bar(x + offset, f1, 0.4, label=f"{label} (mean {tally.mean_f1():.2f})")
    ax.axhline(0.6, color="grey", ls=":", lw=1)
    ax.axhline(0.8, color="black", ls="--", lw=1)
    ax.set_xticks(x, names, rotation=60, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("instance F1 (val houses)")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig


def category_colours() -> np.ndarray:
    """(22, 3) float display colour per category id + 1 (0 = background, black)."""
    import matplotlib.pyplot as plt

    cmap = plt.get_cmap("tab20b", len(layout.CATEGORIES))
    colours = np.array([cmap(i)[:3] for i in range(len(layout.CATEGORIES))])
    return np.vstack([np.zeros((1, 3)), colours])


def plot_examples(result: StudyResult, n: int = 3, seed: int = 0) -> Figure:
    """n val frames (the ones with the most objects among a seeded draw): RGB, the truth, the
    lookup and the CNN, categories in `category_colours`, each map titled with its categories."""
    import matplotlib.pyplot as plt

    val, colours = result.val, category_colours()
    rng = np.random.default_rng(seed)
    candidates = rng.choice(len(val), size=min(len(val), 4 * n), replace=False)
    busy = sorted(candidates, key=lambda i: -len(np.unique(val.semantic[i])))[:n]
    fig, axes = plt.subplots(len(busy), 4, figsize=(10, 2.6 * len(busy)), squeeze=False)
    for row, i in enumerate(busy):
        maps = (val.semantic[i], result.lookup_semantic[i], result.cnn_semantic[i])
        axes[row, 0].imshow(val.rgb[i])
        for col, (semantic, title) in enumerate(zip(maps, ("truth", "lookup", "CNN"), strict=True)):
            axes[row, col + 1].imshow(colours[semantic])
            axes[row, col + 1].set_title(f"{title}: {_names(semantic)}", fontsize=7)
        axes[row, 0].set_title(val.scene_ids[i], fontsize=8)
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.tight_layout()
    return fig


def _names(semantic: np.ndarray, limit: int = 3) -> str:
    """The `limit` largest categories in a map, by pixels."""
    counts = np.bincount(semantic.ravel(), minlength=len(layout.CATEGORIES) + 1)[1:]
    names = list(layout.CATEGORIES)
    top = [names[c] for c in np.argsort(-counts, kind="stable")[:limit] if counts[c] > 0]
    return ", ".join(top) or "nothing"
