"""Pictures of training for notebook 05: loss curves from the stages' log.json files, a
policy's closed-loop behaviour, and the learnability study's confusions and accuracies."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from clcot_kit.core.actions import ACTION_NAMES, N_ACTIONS
from clcot_kit.training.learnability import ClassReport

CURVES = {
    "token_loss": "token cross-entropy (answer turns)",
    "action_loss": "6-way action cross-entropy",
    "action_accuracy": "action accuracy (training batches)",
    "loss": "weighted loss L",
}


def read_log(folder: str | Path) -> list[dict]:
    """A stage's log.json: Trainer's log history, one dict per logging step."""
    path = Path(folder) / "log.json"
    if not path.is_file():
        raise ValueError(f"{path}: no training log here (run the stage first)")
    return json.loads(path.read_text())


def plot_curves(logs: dict[str, list[dict]], keys: tuple[str, ...] = tuple(CURVES)) -> Figure:
    """One panel per key, one line per run (`logs`: label -> log), against the optimizer step."""
    keys = tuple(k for k in keys if any(k in row for log in logs.values() for row in log))
    fig = Figure(figsize=(4.2 * len(keys), 3.2))
    axes = fig.subplots(1, len(keys), squeeze=False)[0]
    for ax, key in zip(axes, keys, strict=True):
        for label, log in logs.items():
            rows = [r for r in log if key in r]
            ax.plot([r["step"] for r in rows], [r[key] for r in rows], label=label)
        ax.set_title(CURVES.get(key, key), fontsize=9)
        ax.set_xlabel("optimizer step")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_behaviour(reports: dict[str, dict[str, float]]) -> Figure:
    """Closed-loop behaviour (training.behaviour) of each policy (`reports`: label -> report):
    its action shares, and what it did against the truth, side by side."""
    fig = Figure(figsize=(11, 3.6))
    left, right = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 1.6]})
    width = 0.8 / max(1, len(reports))
    for i, (label, report) in enumerate(reports.items()):
        shares = {k.split(": ")[1]: v for k, v in report.items() if k.startswith("action share")}
        rest = {k: v for k, v in report.items() if not k.startswith("action share")}
        left.bar([j + i * width for j in range(len(shares))], list(shares.values()), width,
                 label=label)  # fmt: skip
        right.barh([j + i * width for j in range(len(rest))], list(rest.values()), width)
    left.set_xticks([j + 0.4 - width / 2 for j in range(len(shares))], list(shares), rotation=30,
                    fontsize=8)  # fmt: skip
    left.set_title("action shares in closed loop", fontsize=9)
    left.set_ylim(0, 1 + 0.12 * len(reports))  # room above a share of 1 for the legend's lines
    left.legend(fontsize=8, loc="upper center")
    right.set_yticks([j + 0.4 - width / 2 for j in range(len(rest))], list(rest), fontsize=8)
    right.invert_yaxis()
    right.set_xlim(0, 1)
    right.set_title("against the truth it never sees (shares)", fontsize=9)
    for ax in (left, right):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_confusions(reports: dict[str, ClassReport], normalize: bool = True) -> Figure:
    """One confusion matrix per predictor, side by side (rows true, columns predicted; each row
    divided by its count when `normalize`, so a row reads as where that action's samples went)."""
    fig = Figure(figsize=(3.2 * len(reports), 3.4), layout="constrained")
    axes = fig.subplots(1, len(reports), squeeze=False)[0]
    short = [
        n.replace("move_", "").replace("turn_", "").replace("look_", "l.") for n in ACTION_NAMES
    ]
    for ax, (name, rep) in zip(axes, reports.items(), strict=True):
        m = rep.confusion.astype(float)
        if normalize:
            m = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
        ax.imshow(m, cmap="Blues", vmin=0, vmax=1 if normalize else None)
        for (i, j), v in np.ndenumerate(m):
            ax.text(j, i, f"{v:.2f}" if normalize else int(v), ha="center", va="center", fontsize=6)
        ax.set(
            xticks=range(N_ACTIONS),
            yticks=range(N_ACTIONS),
            title=f"{name}\nacc {rep.accuracy:.3f}",
        )
        ax.set_xticklabels(short, rotation=60, fontsize=7)
        ax.set_yticklabels(short, fontsize=7)
        ax.title.set_fontsize(8)
    axes[0].set_ylabel("true action")
    return fig


def plot_accuracy(reports: dict[str, ClassReport]) -> Figure:
    """Held-out accuracy (with its interval) and balanced accuracy per predictor, against the
    majority baseline's accuracy (dashed line)."""
    fig = Figure(figsize=(1.0 + 0.9 * len(reports), 3.4), layout="constrained")
    ax = fig.subplots()
    names = list(reports)
    acc = np.array([reports[n].accuracy for n in names])
    err = np.array([[acc[i] - reports[n].accuracy_low, reports[n].accuracy_high - acc[i]]
                    for i, n in enumerate(names)]).T  # fmt: skip
    x = np.arange(len(names))
    ax.bar(x - 0.2, acc, 0.4, yerr=err, capsize=2, label="accuracy")
    ax.bar(x + 0.2, [reports[n].balanced_accuracy for n in names], 0.4, label="balanced acc.")
    ax.axhline(reports[names[0]].majority_accuracy, ls="--", c="k", lw=1, label="majority")
    ax.set_xticks(x, names, rotation=45, ha="right", fontsize=7)
    ax.set(ylim=(0, 1), ylabel="held-out scenes")
    ax.legend(fontsize=7)
    return fig
