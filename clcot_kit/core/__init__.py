"""The bottom layer: what every stage shares, and nothing that depends on a stage.

Rebuilds no notebook of its own; every notebook uses it. Paper: the task's vocabulary (§III-A) and
the scene and category lists of Table I.

Public names:
- `actions`: the six action ids in Habitat's order, `ACTION_NAMES`, `check_action`;
- `layout`: the `data/` readers (categories, room types, the room-object prior, adjacency);
- `records`: `EpisodeRecord` and `Trajectory`, the JSON records every stage passes on;
- `io`: `write_atomic` (temporary file, fsync, rename) and BOM-tolerant text reading;
- `config`, `config_demos`, `config_annotate`: one dataclass config per component, the presets;
- `datasets`: the table of the paper's datasets (HD-70k/50k/35k, C16, C05, Val);
- `runs`: where a preset's outputs live (`runs/<preset>[-seed<N>]`);
- `stage`, `manifest`, `lock`, `faults`: the one stage mechanism every stage runs through
  (`run_stage`, the `STAGES` table; manifests with checksums; the run folder's lock;
  fault-injection points for the kill tests).

Data flow: `data/*.csv` -> `layout` (checked, with file and line in every error); a preset name ->
`config.get_preset` -> a frozen `Preset` that every stage reads; records and files go out through
`io.write_atomic`, and each stage's folder through `stage.run_stage` (staged, swapped in whole,
with a manifest). Nothing here imports `clcot_kit.sim`, `.demos` or `.hcot`.
"""

from __future__ import annotations

from clcot_kit.core import (
    actions,
    config,
    datasets,
    faults,
    io,
    layout,
    lock,
    manifest,
    records,
    runs,
    stage,
)
from clcot_kit.core.actions import ACTION_NAMES, check_action
from clcot_kit.core.config import Preset, get_preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.records import EpisodeRecord, Trajectory, load_episodes, save_episodes
from clcot_kit.core.runs import run_dir

__all__ = [
    "ACTION_NAMES",
    "EpisodeRecord",
    "Preset",
    "Trajectory",
    "actions",
    "check_action",
    "config",
    "datasets",
    "faults",
    "get_preset",
    "io",
    "layout",
    "load_episodes",
    "lock",
    "manifest",
    "records",
    "run_dir",
    "runs",
    "save_episodes",
    "stage",
    "write_atomic",
]
