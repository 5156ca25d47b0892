"""The demonstration record: what one trajectory recorded for training holds, and its validation.

A *demonstration* is a trajectory recorded for training: the episode, who acted (a human-like
searcher, the shortest-path oracle, a person at the teleop panel), every action and pose, and per
pose what a cleaning rule or a label needs (geodesic distance, how much of a target is in view,
whether stopping there would succeed). Habitat-Web stores its crowd-sourced demonstrations the
same way: one record per episode, frames re-rendered or stored separately.

`Demo.to_dict()` is one JSON line of a demonstration file; `Demo.from_dict` checks every field and
names the file, line and field of a bad value. JSON has no infinity: an unreachable distance
(math.inf in a `Demo`) is written as null. The files themselves (frames, the resumable writer,
the lazy reader) are in clcot_kit.demos.files.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from clcot_kit.core.records import EpisodeRecord, Trajectory

DEMO_SCHEMA_VERSION = 1
SPLITS = ("train", "val", "teleop")
N_ACTIONS = 6
PLANTED_DEFECTS = ("non_navigable_start", "unreachable_start")
# Zip entries carry a modification time; a fixed one makes the bytes depend on the arrays only.


@dataclass
class Demo:
    """One demonstration trajectory (one line of a demos JSONL file)."""

    demo_id: str
    """Unique id within a file, e.g. `train_house_003_0007`."""
    split: str
    """`train`, `val` or `teleop`."""
    episode: EpisodeRecord
    """The task; its geodesic_distance is -1.0 when the start cannot reach the goal (raw data)."""
    demonstrator: str
    """Who acted: `human_like`, `oracle`, `teleop` or any other name."""
    demonstrator_config: dict
    """The demonstrator's settings (JSON values), so the run can be repeated."""
    seed: int
    """Seed of the demonstrator's random choices."""
    actions: list[int]
    """Action ids, Habitat's order (0 stop, 1 forward, 2 left, 3 right, 4 look up, 5 look down)."""
    poses: list[tuple[float, float, float, float]]
    """(x, y, heading, pitch) before the first action and after each: len(actions) + 1 entries."""
    distances: list[float]
    """Geodesic distance to the goal at each pose, metres; math.inf where unreachable."""
    target_visible: list[float]
    """Per pose, the fraction of the frame showing a target instance (0-1)."""
    success_if_stop: list[bool]
    """Per pose, whether calling stop there would succeed."""
    outcome: dict
    """success, spl, soft_spl, distance_to_goal (math.inf if unreachable), path_length,
    collisions, steps."""
    frames: dict | None = None
    """{"file", "count", "height", "width"}; file is relative to the JSONL file's folder."""
    planted: list[str] = field(default_factory=list)
    """Defects the collector planted on purpose (documentation only, cleaning must not read it)."""

    @property
    def n_steps(self) -> int:
        return len(self.actions)

    @property
    def success(self) -> bool:
        return bool(self.outcome.get("success", False))

    @property
    def category(self) -> str:
        return self.episode.object_category

    @property
    def scene_id(self) -> str:
        return self.episode.scene_id

    def to_dict(self) -> dict:
        """The JSON record (inf -> null; numpy scalars become plain numbers)."""
        outcome = dict(self.outcome)
        if "distance_to_goal" in outcome:
            outcome["distance_to_goal"] = _inf_to_null(outcome["distance_to_goal"])
        return {
            "schema_version": DEMO_SCHEMA_VERSION,
            "demo_id": self.demo_id,
            "split": self.split,
            "episode": self.episode.to_dict(),
            "demonstrator": {
                "name": self.demonstrator,
                "config": self.demonstrator_config,
                "seed": int(self.seed),
            },
            "actions": [int(a) for a in self.actions],
            "poses": [[float(v) for v in p] for p in self.poses],
            "distances": [_inf_to_null(v) for v in self.distances],
            "target_visible": [float(v) for v in self.target_visible],
            "success_if_stop": [bool(v) for v in self.success_if_stop],
            "outcome": outcome,
            "frames": None if self.frames is None else dict(self.frames),
            "planted": list(self.planted),
        }

    def to_json_line(self) -> str:
        """One line of a demos file, newline included (NaN anywhere raises ValueError)."""
        return json.dumps(self.to_dict(), sort_keys=True, allow_nan=False) + "\n"

    @classmethod
    def from_dict(cls, d: object, where: str = "demo") -> Demo:
        """Build a Demo from parsed JSON, checking every field; errors name `where`, field."""
        if not isinstance(d, dict):
            raise ValueError(f"{where}: a demo must be a JSON object, got {type(d).__name__}")
        _check_keys(d, where)
        _check(where, "schema_version", d["schema_version"], "version")
        _check(where, "demo_id", d["demo_id"], "name")
        _check(where, "split", d["split"], "split")
        episode = EpisodeRecord.from_dict(d["episode"], where=f"{where}: field 'episode'")
        name, config, seed = _demonstrator(d["demonstrator"], where)
        actions = _actions(d["actions"], where)
        per_pose = {k: _per_pose(d, k, where, len(actions) + 1) for k in _PER_POSE}
        return cls(
            demo_id=d["demo_id"],
            split=d["split"],
            episode=episode,
            demonstrator=name,
            demonstrator_config=config,
            seed=seed,
            actions=actions,
            **per_pose,
            outcome=_outcome(d["outcome"], where),
            frames=_frames_ref(d["frames"], where),
            planted=_planted(d["planted"], where),
        )

    def to_trajectory(self) -> Trajectory:
        """The plain episodes.Trajectory of this demo (agent = demonstrator name)."""
        return Trajectory(
            episode=self.episode,
            agent=self.demonstrator,
            actions=list(self.actions),
            poses=list(self.poses),
            distances=list(self.distances),
            outcome=dict(self.outcome),
        )


# ---- field checks (each raises `where: field 'name' has <value>; expected ...`) ----------------
def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_finite(v: object) -> bool:
    # exact type test: bool is an int subclass, and this runs for every number of every demo read
    return type(v) in (int, float) and math.isfinite(v)


# kind -> (test, what is allowed); every field check below names one of these
_KINDS: dict[str, tuple[Callable[[object], bool], str]] = {
    "version": (
        lambda v: _is_int(v) and v == DEMO_SCHEMA_VERSION,
        f"supported: {DEMO_SCHEMA_VERSION}",
    ),
    "name": (lambda v: isinstance(v, str) and v != "", "expected a non-empty string"),
    "split": (lambda v: v in SPLITS, f"allowed values are {SPLITS}"),
    "str": (lambda v: isinstance(v, str), "expected a string"),
    "object": (lambda v: isinstance(v, dict), "expected a JSON object"),
    "list": (lambda v: isinstance(v, list), "expected a list"),
    "int": (_is_int, "expected an integer"),
    "count": (lambda v: _is_int(v) and v >= 0, "expected an integer >= 0"),
    "bool": (lambda v: isinstance(v, bool), "expected true or false"),
    "number": (_is_finite, "expected a finite number"),
    "distance": (
        lambda v: v is None or (_is_finite(v) and v >= 0),
        "expected a number >= 0 or null",
    ),
    "fraction": (lambda v: _is_finite(v) and 0 <= v <= 1, "expected a number in [0, 1]"),
    "pose": (
        lambda v: isinstance(v, list) and len(v) == 4 and all(map(_is_finite, v)),
        "expected [x, y, heading, pitch] numbers",
    ),
}
_TOP_KEYS = tuple(
    "schema_version demo_id split episode demonstrator actions poses distances target_visible "
    "success_if_stop outcome frames planted".split()
)
# per-pose field -> (kind of each entry, conversion from JSON)
_PER_POSE: dict[str, tuple[str, Callable]] = {
    "poses": ("pose", lambda p: tuple(float(x) for x in p)),
    "distances": ("distance", lambda v: math.inf if v is None else float(v)),
    "target_visible": ("fraction", float),
    "success_if_stop": ("bool", bool),
}
_OUTCOME_KINDS = {
    "success": "bool",
    "spl": "number",
    "soft_spl": "number",
    "distance_to_goal": "distance",
    "path_length": "number",
    "collisions": "count",
    "steps": "count",
}
_FRAME_KINDS = {"file": "name", "count": "count", "height": "count", "width": "count"}


def _check(where: str, name: str, value: object, kind: str) -> None:
    ok, expected = _KINDS[kind]
    if not ok(value):
        raise ValueError(f"{where}: field '{name}' has {_short(value)}; {expected}")


def _check_keys(d: dict, where: str, keys: Iterable[str] = _TOP_KEYS, name: str = "") -> None:
    missing = [k for k in keys if k not in d]
    if missing:
        prefix = f"field '{name}' lacks" if name else "missing field(s)"
        raise ValueError(f"{where}: {prefix} {missing}; it needs {list(keys)}")


def _demonstrator(value: object, where: str) -> tuple[str, dict, int]:
    _check(where, "demonstrator", value, "object")
    _check_keys(value, where, ("name", "config", "seed"), "demonstrator")
    for key, kind in (("name", "str"), ("config", "object"), ("seed", "int")):
        _check(where, f"demonstrator.{key}", value[key], kind)
    return value["name"], value["config"], value["seed"]


def _actions(value: object, where: str) -> list[int]:
    _check(where, "actions", value, "list")
    bad = [a for a in value if not (_is_int(a) and 0 <= a < N_ACTIONS)]
    if bad:
        raise ValueError(
            f"{where}: field 'actions' has {_short(bad[:3])}; allowed values are 0-{N_ACTIONS - 1}"
        )
    return list(value)


def _per_pose(d: dict, name: str, where: str, n: int) -> list:
    kind, convert = _PER_POSE[name]
    value = d[name]
    _check(where, name, value, "list")
    if len(value) != n:
        raise ValueError(
            f"{where}: field '{name}' has {len(value)} entries; expected len(actions) + 1 = {n}"
        )
    ok = _KINDS[kind][0]
    if not all(map(ok, value)):  # one pass in C-speed map; the slow loop only to name the entry
        i = next(i for i, item in enumerate(value) if not ok(item))
        _check(where, f"{name}[{i}]", value[i], kind)
    return [convert(item) for item in value]


def _outcome(value: object, where: str) -> dict:
    _check(where, "outcome", value, "object")
    _check_keys(value, where, _OUTCOME_KINDS, "outcome")
    for key, kind in _OUTCOME_KINDS.items():
        _check(where, f"outcome.{key}", value[key], kind)
    return {**value, "distance_to_goal": _PER_POSE["distances"][1](value["distance_to_goal"])}


def _frames_ref(value: object, where: str) -> dict | None:
    if value is None:
        return None
    _check(where, "frames", value, "object")
    _check_keys(value, where, _FRAME_KINDS, "frames")
    for key, kind in _FRAME_KINDS.items():
        _check(where, f"frames.{key}", value[key], kind)
    if "sha256" in value:  # collected demos carry their frames' checksum; older ones may not
        _check(where, "frames.sha256", value["sha256"], "name")
    return dict(value)


def _planted(value: object, where: str) -> list[str]:
    _check(where, "planted", value, "list")
    for i, item in enumerate(value):
        _check(where, f"planted[{i}]", item, "str")
    return list(value)


def _inf_to_null(v: float) -> float | None:
    return None if v is None or math.isinf(v) else float(v)


def _short(v: object) -> str:
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."
