"""Demonstrations and the paper's dataset cleaning.

Notebook 02. Paper: §IV-A (Habitat-Web's human demonstrations; removing failed, non-navigable,
unreachable and over-500-step trajectories; balancing classes and scene types), Table I (the
datasets) and Table III's Humans row (SR 93.7, SPL 42.5).

Public names: `HumanLikeSearcher` (searches with its own map and a layout prior, never sees the
goal), `ShortestPathOracle`, `Demo` (a recorded trajectory with per-pose flags), `DemoSet` /
`load_demos` / `save_demos` (JSONL plus a frames file per demo), `rollout` (one demonstration
in the env), `collect` (raw collection: planted defects, parallel, resumable; teleop recordings
via `demo_from_trajectory` and `add_demos`), `cleaning` (the paper's cleaning), `table_one` (the
Table I rows and their layout), `analysis` (measuring demonstrations: why training SPL is above
validation's). The searcher's frontier scoring is `frontier_choice`. `FrontierExplorer` (a
classic frontier explorer with perfect recognition, with or without the layout prior) and
`prior_study` (what the prior is worth, benchmarks/prior_worth.py) measure the houses' priors.
`ReactiveDemonstrator` keeps no map: its every action follows from its frame, its last step and
its last actions (issue 12, §0's second route; clcot_kit.training.reactive_study).

Data flow: sampled episodes (`clcot_kit.sim`) -> `collect` runs both demonstrators in `ObjectNavEnv`
and writes `demos/raw/` -> `cleaning` removes the defects, balances, and cuts the raw set into the
rows of Table I (`clcot_kit.core.datasets`) in `demos/clean/`. The H-CoT stage reads those files.
"""

from __future__ import annotations

from clcot_kit.demos import (
    analysis,
    cleaning,
    collect,
    egomap,
    explorer,
    files,
    frontier_choice,
    oracle,
    prior_study,
    reactive,
    record,
    rollout,
    searcher,
    steering,
    table_one,
)
from clcot_kit.demos.explorer import FrontierExplorer
from clcot_kit.demos.files import DemoSet, load_demos, save_demos
from clcot_kit.demos.oracle import ShortestPathOracle
from clcot_kit.demos.reactive import ReactiveDemonstrator
from clcot_kit.demos.record import Demo
from clcot_kit.demos.searcher import HumanLikeSearcher

__all__ = [
    "Demo",
    "DemoSet",
    "FrontierExplorer",
    "HumanLikeSearcher",
    "ReactiveDemonstrator",
    "ShortestPathOracle",
    "analysis",
    "cleaning",
    "collect",
    "egomap",
    "explorer",
    "files",
    "frontier_choice",
    "load_demos",
    "oracle",
    "prior_study",
    "reactive",
    "record",
    "rollout",
    "save_demos",
    "searcher",
    "steering",
    "table_one",
]
