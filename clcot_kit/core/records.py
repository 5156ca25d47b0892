"""Episode records and recorded trajectories, as JSON files.

An *episode* is the task given to an agent: a scene, a target category, a start pose, and the
geodesic distance from that pose to the nearest goal view point (Habitat stores the same in its
episode datasets). `ObjectNavEnv.reset(options={"episode": record})` replays a record exactly.

A *trajectory* is what an agent did in an episode: its actions, the pose after every step and the
outcome. The teleop panel and the demonstrators write trajectories.

Files are written atomically (a temporary file in the same folder, then a rename), so an interrupted
write never leaves a half-written file behind.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from clcot_kit.core.io import write_atomic

EPISODE_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class EpisodeRecord:
    episode_id: str
    """Unique id within a set, e.g. `val_house_012_0007`."""
    preset: str
    """Preset whose house generator made the scene (the scene id alone does not fix the house)."""
    scene_id: str
    """Scene id, `house_000`, ..."""
    object_category: str
    """Target category name (data/categories.csv)."""
    start_position: tuple[float, float]
    """Start (x, y) in metres."""
    start_heading: float
    """Start heading in radians (0 looks along +x, counter-clockwise)."""
    geodesic_distance: float
    """Geodesic distance from the start to the nearest goal view point, metres."""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["start_position"] = list(self.start_position)
        d["schema_version"] = EPISODE_SCHEMA_VERSION
        return d

    @classmethod
    def from_dict(cls, d: object, where: str = "episode") -> EpisodeRecord:
        """Build a record from parsed JSON; bad input names `where` (file:line) and the field."""
        if not isinstance(d, dict):
            raise ValueError(f"{where}: an episode must be a JSON object, got {type(d).__name__}")
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in d]
        if missing:
            raise ValueError(f"{where}: missing field(s) {missing}; an episode needs {names}")
        version = d.get("schema_version", EPISODE_SCHEMA_VERSION)
        if version != EPISODE_SCHEMA_VERSION:
            raise ValueError(
                f"{where}: field 'schema_version' is {version!r}; "
                f"supported: {EPISODE_SCHEMA_VERSION}"
            )
        for name in ("episode_id", "preset", "scene_id", "object_category"):
            if not isinstance(d[name], str):
                raise ValueError(f"{where}: field '{name}' must be a string, got {d[name]!r}")
        pos = d["start_position"]
        if not (
            isinstance(pos, list | tuple) and len(pos) == 2 and all(_is_finite(v) for v in pos)
        ):
            raise ValueError(f"{where}: field 'start_position' must be [x, y] numbers, got {pos!r}")
        for name in ("start_heading", "geodesic_distance"):
            if not _is_finite(d[name]):
                raise ValueError(
                    f"{where}: field '{name}' must be a finite number, got {d[name]!r}"
                )
        return cls(
            episode_id=d["episode_id"],
            preset=d["preset"],
            scene_id=d["scene_id"],
            object_category=d["object_category"],
            start_position=(float(pos[0]), float(pos[1])),
            start_heading=float(d["start_heading"]),
            geodesic_distance=float(d["geodesic_distance"]),
        )


@dataclass
class Trajectory:
    """What an agent did in one episode."""

    episode: EpisodeRecord
    """The episode that was run."""
    agent: str = ""
    """Who acted: `teleop`, `random`, a demonstrator name, a model name."""
    actions: list[int] = field(default_factory=list)
    """Action ids, Habitat's order (0 stop, 1 forward, 2 left, 3 right, 4 look up, 5 look down)."""
    poses: list[tuple[float, float, float, float]] = field(default_factory=list)
    """(x, y, heading, pitch) before the first action and after each: len(actions) + 1 entries."""
    distances: list[float] = field(default_factory=list)
    """Geodesic distance to goal at each pose."""
    outcome: dict = field(default_factory=dict)
    """Final info: success, spl, soft_spl, distance_to_goal, path_length, collisions, steps."""

    def to_dict(self) -> dict:
        return {
            "schema_version": EPISODE_SCHEMA_VERSION,
            "episode": self.episode.to_dict(),
            "agent": self.agent,
            "actions": list(self.actions),
            "poses": [list(p) for p in self.poses],
            "distances": list(self.distances),
            "outcome": dict(self.outcome),
        }

    @classmethod
    def from_dict(cls, d: object, where: str = "trajectory") -> Trajectory:
        if not isinstance(d, dict) or "episode" not in d:
            raise ValueError(f"{where}: a trajectory must be a JSON object with an 'episode' field")
        actions = _list_field(d, "actions", where)
        bad = [a for a in actions if not (type(a) is int and 0 <= a <= 5)]
        if bad:
            raise ValueError(f"{where}: field 'actions' has {bad[:3]}; allowed values are 0-5")
        poses = _list_field(d, "poses", where)
        for i, p in enumerate(poses):
            if not (isinstance(p, list | tuple) and len(p) == 4 and all(map(_is_finite, p))):
                raise ValueError(
                    f"{where}: field 'poses' entry {i} is {p!r}; expected [x, y, heading, pitch]"
                )
        poses = [tuple(float(v) for v in p) for p in poses]
        distances = _list_field(d, "distances", where)
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in distances):
            raise ValueError(f"{where}: field 'distances' must hold numbers")
        if poses and len(poses) != len(actions) + 1:
            raise ValueError(
                f"{where}: field 'poses' has {len(poses)} entries; expected len(actions) + 1 = "
                f"{len(actions) + 1}"
            )
        return cls(
            episode=EpisodeRecord.from_dict(d["episode"], where=f"{where}: field 'episode'"),
            agent=str(d.get("agent", "")),
            actions=list(actions),
            poses=poses,
            distances=[float(v) for v in distances],
            outcome=dict(d.get("outcome", {})),
        )

    def save(self, path: str | Path) -> Path:
        return write_atomic(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        return cls.from_dict(_read_json(path), where=str(path))


# ---- files ------------------------------------------------------------------------------------
def save_episodes(path: str | Path, records: list[EpisodeRecord]) -> Path:
    """Write episode records as JSON Lines (one record per line), atomically; an episode id that
    appears twice raises (a downstream stage would count it twice)."""
    check_unique_ids([r.episode_id for r in records], f"{path}: episode")
    text = "".join(json.dumps(r.to_dict(), sort_keys=True) + "\n" for r in records)
    return write_atomic(path, text)


def check_unique_ids(ids: list[str], what: str) -> None:
    """Raise ValueError naming the first id that appears twice (`what` names the file and kind)."""
    seen: set[str] = set()
    for i, item in enumerate(ids):
        if item in seen:
            raise ValueError(f"{what} id {item!r} appears twice (record {i + 1}); ids are unique")
        seen.add(item)


def load_episodes(path: str | Path) -> list[EpisodeRecord]:
    """Read a JSON Lines episode file; errors name the file, the line and the field."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"episode file {path} does not exist")
    records = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{path}:{lineno}"
        try:
            d = json.loads(line)
        except json.JSONDecodeError as err:
            raise ValueError(f"{where}: not valid JSON ({err.msg} at column {err.colno})") from None
        records.append(EpisodeRecord.from_dict(d, where=where))
    return records


def _read_json(path: str | Path) -> object:
    path = Path(path)
    if not path.exists():
        raise ValueError(f"file {path} does not exist")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(
            f"{path}:{err.lineno}: not valid JSON ({err.msg} at column {err.colno})"
        ) from None


def _list_field(d: dict, name: str, where: str) -> list:
    value = d.get(name, [])
    if not isinstance(value, list):
        raise ValueError(f"{where}: field '{name}' must be a list, got {type(value).__name__}")
    return value


def _is_finite(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
