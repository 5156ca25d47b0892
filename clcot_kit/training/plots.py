"""Pictures of training for notebook 05: loss curves from the stages' log.json files, and a
policy's closed-loop behaviour."""

from __future__ import annotations

import json
from pathlib import Path

from matplotlib.figure import Figure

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
    left.legend(fontsize=8)
    right.set_yticks([j + 0.4 - width / 2 for j in range(len(rest))], list(rest), fontsize=8)
    right.invert_yaxis()
    right.set_xlim(0, 1)
    right.set_title("against the truth it never sees (shares)", fontsize=9)
    for ax in (left, right):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
