"""Tests for clcot_kit.core.layout: the real data files load, and every broken input is named."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from clcot_kit.core import layout

HABITAT_IDS = (
    "chair table picture cabinet cushion sofa bed chest_of_drawers plant sink toilet stool towel "
    "tv_monitor shower bathtub counter fireplace gym_equipment seating clothes"
).split()


# ---- the real files ---------------------------------------------------------------------------
def test_categories_are_habitats_21_with_the_papers_split():
    assert tuple(layout.CATEGORIES) == tuple(HABITAT_IDS)
    assert [layout.CATEGORIES[n].id for n in HABITAT_IDS] == list(range(21))
    assert layout.CATEGORIES[13].name == "tv_monitor" and layout.CATEGORIES["sofa"].id == 5
    assert set(layout.UNSEEN_CATEGORIES) == {
        "counter",
        "bed",
        "toilet",
        "chest_of_drawers",
        "plant",
    }
    assert len(layout.SEEN_CATEGORIES) == 16
    assert set(layout.SEEN_CATEGORIES).isdisjoint(layout.UNSEEN_CATEGORIES)
    assert layout.UNSEEN_CATEGORIES == ("bed", "chest_of_drawers", "plant", "toilet", "counter")


def test_category_appearance_matches_the_documented_profiles():
    picture, towel, tv = (layout.CATEGORIES[n] for n in ("picture", "towel", "tv_monitor"))
    assert (picture.z0, picture.z1) == (1.2, 1.7) and picture.placements == ("wall",)
    assert (towel.z0, towel.z1) == (0.9, 1.5) and (tv.z0, tv.z1) == (0.6, 1.2)
    assert layout.CATEGORIES["cushion"].z1 <= 0.45
    assert "corner" in layout.CATEGORIES["shower"].placements
    for c in layout.CATEGORIES.values():
        assert 0 <= c.z0 < c.z1 and 0 < c.width[0] <= c.width[1] and 0 < c.depth[0] <= c.depth[1]


def _distance(a, b) -> float:
    return float(np.linalg.norm(np.subtract(a, b, dtype=float)))


LOOK_ALIKES = {  # issue 11: look-alikes share colours and differ in shape, size or room
    "cabinetry": ("cabinet", "chest_of_drawers", "counter"),
    "upholstery": ("chair", "sofa", "stool", "seating"),
    "flat": ("picture", "tv_monitor"),
    "textile": ("towel", "clothes"),
    "ceramic": ("sink", "toilet", "shower", "bathtub"),
    "linen": ("cushion", "bed"),
}


def test_look_alikes_share_colours_and_differ_in_shape():
    looks = layout.CATEGORIES.looks()
    assert {k: v for k, v in looks.items() if len(v) > 1} == LOOK_ALIKES
    for names in LOOK_ALIKES.values():
        for a, b in itertools.combinations([layout.CATEGORIES[n] for n in names], 2):
            assert (a.color, a.top_color) == (b.color, b.top_color), (a.name, b.name)
            # learnable: a height profile or a footprint at least 14 cm apart, or another room
            profile = max(abs(a.z0 - b.z0), abs(a.z1 - b.z1))
            width = abs(sum(a.width) - sum(b.width)) / 2
            assert profile >= 0.14 or width >= 0.14, (a.name, b.name)


def test_different_looks_have_distinct_colours():
    firsts = [layout.CATEGORIES[names[0]] for names in layout.CATEGORIES.looks().values()]
    for a, b in itertools.combinations(firsts, 2):
        assert _distance(a.color, b.color) >= 45, (a.name, b.name)
        assert _distance(a.color + a.top_color, b.color + b.top_color) >= 75, (a.name, b.name)
    for c, r in itertools.product(firsts, layout.ROOM_TYPES.values()):
        assert _distance(c.color, r.wall_color) >= 40, (c.name, r.name)
        assert _distance(c.color, r.floor_color) >= 20, (c.name, r.name)


def test_patterns_and_variation_are_read():
    sofa = layout.CATEGORIES["sofa"]
    assert (sofa.look, sofa.pattern, sofa.pattern_size, sofa.vary) == (
        "upholstery",
        "seams",
        0.42,
        0.12,
    )
    assert layout.CATEGORIES["toilet"].pattern == "plain"
    for c in layout.CATEGORIES.values():
        assert c.pattern in layout.PATTERNS and 0 <= c.vary <= 0.5
        assert (c.pattern_size == 0) == (c.pattern == "plain"), c.name


def test_room_types_are_recognisable_by_floor_and_wall():
    rooms = layout.ROOM_TYPES
    required = "bedroom bathroom kitchen living_room dining_room hallway office gym laundry"
    assert set(required.split()) <= set(rooms)
    for a, b in itertools.combinations(rooms.values(), 2):
        assert _distance(a.floor_color + a.wall_color, b.floor_color + b.wall_color) >= 45


def test_prior_is_realistic():
    prior = layout.OBJECT_PRIOR
    for category in ("toilet", "sink", "towel", "shower", "bathtub"):
        assert prior.get("bathroom", category).probability >= 0.5
    assert prior.get("bedroom", "bed").probability > 0.9
    assert prior.get("kitchen", "counter").probability > 0.9
    assert prior.get("gym", "gym_equipment").probability > 0.9
    assert prior.get("kitchen", "toilet").probability == 0  # unlisted pairs never occur
    assert prior.get("dining_room", "chair").mean_count >= 2
    assert all(e.mean_count >= 1 for e in prior.entries.values())
    for name in layout.CATEGORIES:  # every category can occur somewhere
        assert any(prior.get(r, name).probability > 0 for r in layout.ROOM_TYPES)
    assert layout.ROOM_ADJACENCY.door_probability("dining_room", "kitchen") == 1.0


def test_lookups_and_their_errors():
    assert layout.category_id("bed") == 6 and layout.category_name(6) == "bed"
    assert layout.category_name(np.int64(20)) == "clothes"
    with pytest.raises(ValueError, match="unknown category 'couch'.*chair, table"):
        layout.category_id("couch")
    with pytest.raises(ValueError, match="unknown category id 21; allowed values: 0-20"):
        layout.category_name(21)
    with pytest.raises(ValueError, match="allowed values: 0-20"):
        layout.category_name("bed")
    with pytest.raises(ValueError, match="unknown room type 'attic'.*bedroom"):
        layout.room_type("attic")


# ---- broken copies ----------------------------------------------------------------------------
def _broken(tmp_path: Path, name: str, prefix: str, old: str, new: str) -> tuple[Path, int]:
    """Copy data/<name> with `old` replaced by `new` on the first line starting with `prefix`;
    return the copy and the 1-based number of the changed line."""
    lines = (layout.DATA_DIR / name).read_text().splitlines(keepends=True)
    index = next(i for i, line in enumerate(lines) if line.startswith(prefix))
    assert old in lines[index]
    lines[index] = lines[index].replace(old, new, 1)
    path = tmp_path / name
    path.write_text("".join(lines))
    return path, index + 1


CATEGORY_CASES = [
    # (line prefix, old, new, field named in the error)
    ("0,chair", ",center|wall|corner", "", None),  # wrong column count
    ("3,cabinet", "0.0,1.8", "low,1.8", "z0"),  # non-numeric
    ("5,sofa", "1.6,2.2", "-1.6,2.2", "width_min"),  # negative size
    ("2,picture", "1.2,1.7", "1.7,1.2", "z1"),  # z0 >= z1
    ("6,bed", "200,150,160", "200,300,160", "side_g"),  # colour not 0-255
    ("10,toilet", ",0.06,plain", ",0.9,plain", "vary"),  # too much variation
    ("11,stool", ",plain,0.0", ",zebra,0.0", "pattern"),  # unknown pattern
    ("12,towel", ",stripes,0.12", ",stripes,0.0", "pattern_size"),  # a pattern needs a size
    ("7,chest", "chest_of_drawers", "bed", "name"),  # duplicate name
    ("8,plant", "8,plant", "7,plant", "id"),  # duplicate id
    ("9,sink", "seen", "maybe", "split"),
    ("4,cushion", "center|wall|corner", "center|shelf", "placements"),
]


@pytest.mark.parametrize("prefix, old, new, field", CATEGORY_CASES)
def test_broken_categories_name_file_line_field(tmp_path, prefix, old, new, field):
    path, line = _broken(tmp_path, "categories.csv", prefix, old, new)
    message = f"{path}, line {line}" + (f", field '{field}'" if field else ": expected 20 values")
    with pytest.raises(ValueError, match=message.replace("|", r"\|")):
        layout.load_categories(path)


def test_unknown_header_is_named(tmp_path):
    path, line = _broken(tmp_path, "categories.csv", "id,name", "side_r", "side_red")
    with pytest.raises(ValueError, match=f"line {line}: header.*unknown column.*side_red"):
        layout.load_categories(path)


ROOM_CASES = [
    ("kitchen", "3.0,4.5", "3.0,-4.5", "max_size"),
    ("bedroom", ",0.95,4", ",0.95,four", "max_count"),
    ("gym", ",0.15,1", ",1.15,1", "p_in_house"),
    ("office", "office", "bedroom", "name"),
    ("laundry", "185,170,160", "185,170,256", "floor_b"),
]


@pytest.mark.parametrize("prefix, old, new, field", ROOM_CASES)
def test_broken_rooms_name_file_line_field(tmp_path, prefix, old, new, field):
    path, line = _broken(tmp_path, "rooms.csv", prefix, old, new)
    with pytest.raises(ValueError, match=f"{path}, line {line}, field '{field}'"):
        layout.load_room_types(path)


PRIOR_CASES = [
    ("bedroom,bed", "bedroom,bed", "bedroom,hammock", "category"),
    ("gym,towel", "gym,towel", "garage,towel", "room_type"),
    ("bathroom,toilet", "0.95", "1.5", "probability"),
    ("kitchen,sink", "0.9", "-0.1", "probability"),
    ("office,chair", "1.3", "many", "mean_count"),
    ("office,plant", "office,plant", "office,chair", "category"),  # duplicate pair
]


@pytest.mark.parametrize("prefix, old, new, field", PRIOR_CASES)
def test_broken_prior_names_file_line_field(tmp_path, prefix, old, new, field):
    path, line = _broken(tmp_path, "room_object_prior.csv", prefix, old, new)
    with pytest.raises(ValueError, match=f"{path}, line {line}, field '{field}'"):
        layout.load_room_object_prior(path)


def test_broken_adjacency_and_missing_file(tmp_path):
    path, line = _broken(tmp_path, "room_adjacency.csv", "kitchen,dining", "dining_room", "cellar")
    with pytest.raises(ValueError, match=f"{path}, line {line}, field 'room_b'.*cellar"):
        layout.load_room_adjacency(path)
    with pytest.raises(ValueError, match="nothing.csv: data file not found"):
        layout.load_categories(tmp_path / "nothing.csv")


def test_comments_and_blank_lines_are_skipped(tmp_path):
    text = (layout.DATA_DIR / "rooms.csv").read_text()
    path = tmp_path / "rooms.csv"
    path.write_text("# extra comment\n\n" + text.replace("\ngym,", "\n# a comment\n\ngym,"))
    assert layout.load_room_types(path) == layout.ROOM_TYPES


@pytest.mark.parametrize("name", ["categories.csv", "rooms.csv"])
def test_a_byte_order_mark_is_read_as_nothing(tmp_path, name):
    """Spreadsheet programs save CSV as UTF-8 with a BOM; it must not stick to the first name."""
    path = tmp_path / name
    path.write_text((layout.DATA_DIR / name).read_text(), encoding="utf-8-sig")
    assert path.read_bytes().startswith(b"\xef\xbb\xbf")
    loaders = {"categories.csv": layout.load_categories, "rooms.csv": layout.load_room_types}
    default = loaders[name]()
    assert dict(loaders[name](path).items()) == dict(default.items())


def test_a_byte_order_mark_before_the_header_line(tmp_path):
    """Without the comment lines the BOM sits right before the first column's name."""
    text = (layout.DATA_DIR / "room_adjacency.csv").read_text()
    data = [line for line in text.splitlines() if not line.startswith("#")]
    path = tmp_path / "room_adjacency.csv"
    path.write_text("\n".join(data) + "\n", encoding="utf-8-sig")
    assert data[0].startswith("room_a,") and path.read_bytes()[:3] == b"\xef\xbb\xbf"
    assert layout.load_room_adjacency(path) == layout.ROOM_ADJACENCY
