"""Where a preset's outputs live: `runs/<preset>` for seed 0, `runs/<preset>-seed<N>` otherwise.

The command line, the pipeline and the notebooks all call `run_dir`, so a notebook finds what
`make reproduce` wrote, for any seed.
"""

from __future__ import annotations

from pathlib import Path

RUNS_DIR = Path(__file__).resolve().parents[2] / "runs"
"""The repository's runs/ folder (git-ignored)."""


def run_name(preset_name: str, seed: int = 0) -> str:
    """The folder name of a preset's run: `small`, or `small-seed3` for seed 3."""
    return preset_name if seed == 0 else f"{preset_name}-seed{seed}"


def run_dir(preset, root: str | Path | None = None) -> Path:
    """The output folder of `preset` (a Preset) under `root` (default: the repository's runs/)."""
    return Path(root if root is not None else RUNS_DIR) / run_name(preset.name, preset.seed)


def stage_command(stage: str, preset, out: str | Path) -> str:
    """The command that (re)builds `stage` for the run in folder `out`, e.g.
    "python -m clcot_kit clean --preset tiny --seed 2 --out /tmp/r": what a "run ... first" hint
    prints, with `--seed` and `--out` whenever they differ from the defaults, so that pasting it
    writes where the failing stage reads."""
    return _command(stage, preset.name, preset.seed, Path(out).parent)


def command_for_folder(stage: str, folder: str | Path) -> str:
    """`stage_command` for code that has only a run folder (runs/<preset>[-seed<N>]), such as a
    loader handed `runs/tiny/qa`'s parent: the preset and seed are read back from its name."""
    folder = Path(folder)
    name, _, seed = folder.name.partition("-seed")
    return _command(stage, name, int(seed) if seed.isdigit() else 0, folder.parent)


def _command(stage: str, preset_name: str, seed: int, root: Path) -> str:
    parts = ["python -m clcot_kit", stage, "--preset", preset_name]
    if seed != 0:
        parts += ["--seed", str(seed)]
    if root.resolve() != RUNS_DIR.resolve():
        parts += ["--out", str(root)]
    return " ".join(parts)
