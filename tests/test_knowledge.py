"""Knowledge sources: posteriors, plausibilities, relevance; counting; the embedding cache."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from clcot_kit.core import layout
from clcot_kit.core.config import KnowledgeConfig, get_preset
from clcot_kit.hcot import knowledge, knowledge_embedding
from clcot_kit.hcot.answerers import make_knowledge
from clcot_kit.hcot.knowledge import CooccurrenceKnowledge, PriorKnowledge
from clcot_kit.hcot.knowledge_embedding import EmbeddingKnowledge
from clcot_kit.sim.house import scene_ids
from clcot_kit.sim.scene import OBJECT, Box, Room, Scene

ROOMS = tuple(layout.ROOM_TYPES)
CATEGORIES = tuple(layout.CATEGORIES)


# ---- fixtures -----------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def model():
    """The real pretrained model, loaded once for the whole session (offline)."""
    assert os.environ.get("HF_HUB_OFFLINE") == "1"  # conftest sets it: nothing may download
    return knowledge_embedding.load_embedding_model()


@pytest.fixture(scope="session")
def embedding(model) -> EmbeddingKnowledge:
    return EmbeddingKnowledge(model)


@pytest.fixture(scope="session")
def cooccurrence() -> CooccurrenceKnowledge:
    return CooccurrenceKnowledge.from_preset(get_preset("tiny"))


@pytest.fixture(scope="session")
def prior() -> PriorKnowledge:
    return PriorKnowledge()


@pytest.fixture(params=["prior", "cooccurrence", "embedding"])
def source(request):
    return request.getfixturevalue(request.param)


def _object(box_id: int, category: str, room_id: int) -> Box:
    x = float(box_id)  # footprints do not matter to counting; keep them distinct anyway
    cat = layout.CATEGORIES[category]
    return Box(box_id, OBJECT, x, 0.0, x + 0.5, 0.5, cat.z0, cat.z1, cat.color, cat.top_color,
               category, cat.id, room_id)  # fmt: skip


def _scene(scene_id: str, room_types: list[str], objects: list[tuple[str, int]]) -> Scene:
    rooms = [Room(i, t, 4.0 * i, 0.0, 4.0 * i + 3.9, 3.0) for i, t in enumerate(room_types)]
    boxes = [_object(i, c, r) for i, (c, r) in enumerate(objects)]
    return Scene(scene_id, 0, 4.0 * len(rooms), 3.0, 2.5, rooms, [], boxes)


@pytest.fixture
def hand_made() -> list[Scene]:
    """Two houses whose counts are worked out by hand in the tests below."""
    a = _scene(
        "a",
        ["hallway", "bathroom"],
        [("picture", 0), ("toilet", 1), ("towel", 1), ("towel", 1)],  # two towels: one presence
    )
    b = _scene(
        "b",
        ["hallway", "bathroom", "bedroom"],
        [("toilet", 1), ("bed", 2), ("towel", 2), ("picture", 2)],
    )
    return [a, b]


# ---- every source -------------------------------------------------------------------------------
def _best(posterior: dict[str, float]) -> str:
    return max(posterior, key=posterior.__getitem__)


@pytest.mark.parametrize("seen", [[], ["toilet"], ["toilet", "towel", "towel"], ["bed", "sofa"]])
def test_room_posterior_is_a_distribution_over_every_room_type(source, seen):
    posterior = source.room_given_objects(seen)
    assert tuple(posterior) == ROOMS
    assert all(0.0 <= p <= 1.0 for p in posterior.values())
    assert sum(posterior.values()) == pytest.approx(1.0, abs=1e-12)


def test_rooms_are_recognised_from_their_defining_objects(source):
    assert _best(source.room_given_objects(["toilet", "towel"])) == "bathroom"
    assert _best(source.room_given_objects(["bed"])) == "bedroom"


def test_counter_and_sink_mean_kitchen(source):
    # The embedding model agrees too (kitchen 0.47, bathroom 0.21), if less sure than the prior.
    assert _best(source.room_given_objects(["counter", "sink"])) == "kitchen"


def test_repeated_categories_count_once(source):
    once = source.room_given_objects(["towel", "toilet"])
    assert source.room_given_objects(["toilet", "towel", "towel", "toilet"]) == once


def test_relevance_and_plausibility_are_in_the_unit_interval(source):
    _, relevance = knowledge.relevance_table(source)
    _, _, plausibility = knowledge.room_object_table(source)
    assert relevance.shape == (21, 21) and plausibility.shape == (9, 21)
    assert relevance.min() >= 0.0 and relevance.max() <= 1.0
    assert plausibility.min() >= 0.0 and plausibility.max() <= 1.0
    assert np.all(np.diag(relevance) == 1.0)
    # Semantics every source should get: a cushion points to a sofa more than to a sink.
    assert source.relevance("cushion", "sofa") > source.relevance("cushion", "sink")
    assert source.target_in_room("toilet", "bathroom") > source.target_in_room("toilet", "kitchen")


def test_bad_names_are_rejected_with_the_allowed_values(source):
    with pytest.raises(ValueError, match="unknown category 'sofaa'.*allowed values: chair"):
        source.room_given_objects(["sofaa"])
    with pytest.raises(ValueError, match="unknown room type 'attic'.*hallway"):
        source.target_in_room("bed", "attic")
    with pytest.raises(ValueError, match="unknown category 'Bed'"):
        source.relevance("Bed", "bed")
    with pytest.raises(ValueError, match="sequence of names"):
        source.room_given_objects("bed")


def test_answers_are_deterministic(source):
    again = {
        "prior": PriorKnowledge,
        "cooccurrence": lambda: CooccurrenceKnowledge.from_preset(get_preset("tiny")),
        "embedding": lambda: EmbeddingKnowledge.from_tables(source.tables()),
    }[source.name]()
    assert again.room_given_objects(["chair", "table"]) == source.room_given_objects(
        ["table", "chair"]
    )
    assert (
        knowledge.relevance_table(again)[1].tolist()
        == knowledge.relevance_table(source)[1].tolist()
    )


# ---- the prior ----------------------------------------------------------------------------------
def test_prior_answers_from_the_data_files(prior):
    assert prior.target_in_room("toilet", "bathroom") == 0.95
    assert prior.target_in_room("toilet", "bedroom") == 0.0  # never listed: never happens
    # Empty evidence: the room frequencies of rooms.csv (p_in_house, normalised).
    frequencies = np.array([t.p_in_house for t in layout.ROOM_TYPES.values()])
    empty = prior.room_given_objects([])
    assert list(empty.values()) == pytest.approx(frequencies / frequencies.sum(), abs=1e-12)
    # {bed}: P(r) * P(bed | r), floored at 0.01 where the prior never puts a bed.
    bed = {r: layout.OBJECT_PRIOR.get(r, "bed").probability or 0.01 for r in ROOMS}
    weights = {r: layout.ROOM_TYPES[r].p_in_house * bed[r] for r in ROOMS}
    total = sum(weights.values())
    assert prior.room_given_objects(["bed"]) == pytest.approx(
        {r: w / total for r, w in weights.items()}
    )


def test_prior_relevance_sums_over_the_rooms_the_object_is_in(prior):
    # A toilet occurs only in bathrooms, so P(towel in the room | toilet) = P(towel | bathroom).
    assert [r for r in ROOMS if layout.OBJECT_PRIOR.get(r, "toilet").probability > 0] == [
        "bathroom"
    ]
    assert prior.relevance("toilet", "towel") == pytest.approx(0.95)
    assert prior.relevance("toilet", "bed") == 0.0
    # A sofa: living rooms (p_in_house 0.85 x 0.95) and offices (0.35 x 0.15); cushions in both?
    living, office = 0.85 * 0.95, 0.35 * 0.15
    expected = (living * 0.9 + office * 0.0) / (living + office)  # no cushion in offices
    assert prior.relevance("sofa", "cushion") == pytest.approx(expected, abs=1e-12)


def test_prior_agrees_with_itself(prior):
    numbers = knowledge.agreement_with_prior(prior)
    assert numbers["room_top1"] == numbers["room_rho"] == numbers["relevance_rho"] == 1.0
    assert numbers["single_object_top1"] == 1.0


# ---- co-occurrence ------------------------------------------------------------------------------
def test_cooccurrence_counts_hand_made_scenes_exactly(hand_made):
    source = CooccurrenceKnowledge.from_scenes(hand_made)
    counts = source.counts
    assert dict(zip(ROOMS, counts.rooms_of_type.tolist(), strict=True)) == {
        "hallway": 2, "living_room": 0, "dining_room": 0, "kitchen": 0, "laundry": 0,
        "bedroom": 1, "bathroom": 2, "office": 0, "gym": 0,
    }  # fmt: skip
    index = CATEGORIES.index
    assert counts.rooms_with[ROOMS.index("bathroom"), index("towel")] == 1  # 2 towels, 1 room
    assert counts.rooms_holding_both[index("towel"), index("bed")] == 1
    # Laplace with a = 1: (k + 1) / (n + 2).
    assert source.target_in_room("toilet", "bathroom") == 3 / 4  # 2 of 2 bathrooms
    assert source.target_in_room("towel", "bathroom") == 2 / 4  # 1 of 2
    assert source.target_in_room("bed", "bedroom") == 2 / 3  # 1 of 1
    assert source.target_in_room("toilet", "hallway") == 1 / 4  # 0 of 2
    assert source.target_in_room("sofa", "kitchen") == 1 / 2  # no kitchen seen: don't know
    # Relevance counted per room: (rooms with both + 1) / (rooms with obj + 2).
    assert source.relevance("towel", "toilet") == 2 / 4
    assert source.relevance("bed", "towel") == 2 / 3
    assert source.relevance("toilet", "bed") == 1 / 4
    assert source.relevance("toilet", "toilet") == 1.0
    # Room prior (n + 1) / (5 + 9); the {toilet} posterior is P(r) P(toilet | r), normalised.
    assert source.room_given_objects([])["hallway"] == pytest.approx(3 / 14, abs=1e-12)
    weights = {r: 1 * 0.5 for r in ROOMS} | {"hallway": 3 / 4, "bathroom": 9 / 4, "bedroom": 2 / 3}
    expected = weights["bathroom"] / sum(weights.values())
    assert source.room_given_objects(["toilet"])["bathroom"] == pytest.approx(expected, abs=1e-12)
    assert source.scene_ids == ("a", "b")


def test_cooccurrence_smoothing_is_configurable_and_checked(hand_made):
    source = CooccurrenceKnowledge.from_scenes(hand_made, KnowledgeConfig(laplace_alpha=0.5))
    assert source.target_in_room("toilet", "bathroom") == 2.5 / 3
    with pytest.raises(ValueError, match="laplace_alpha must be > 0"):
        CooccurrenceKnowledge.from_scenes(hand_made, KnowledgeConfig(laplace_alpha=0.0))


def test_cooccurrence_rejects_objects_outside_the_rooms(hand_made):
    broken = _scene("broken", ["hallway"], [("bed", 3)])
    with pytest.raises(ValueError, match="broken: box 0 has room_id 3; allowed: 0-0"):
        CooccurrenceKnowledge.from_scenes([broken])


def test_from_preset_counts_training_scenes_only(cooccurrence):
    ids = scene_ids(get_preset("tiny").splits)
    assert cooccurrence.scene_ids == tuple(ids["train"])
    assert not set(cooccurrence.scene_ids) & set(ids["val"])
    subset = CooccurrenceKnowledge.from_preset(get_preset("tiny"), split="train_2")
    assert subset.scene_ids == tuple(ids["train"][:2])
    with pytest.raises(ValueError, match="split 'val' cannot be counted; allowed: train"):
        CooccurrenceKnowledge.from_preset(get_preset("tiny"), split="val")


# ---- embedding ----------------------------------------------------------------------------------
def test_embedding_tables_round_trip(embedding, tmp_path):
    tables = embedding.tables()
    assert len(tables["object_room_similarity"]) == 21
    values = np.array(tables["object_room_similarity"])
    assert np.all(np.round(values, 4) == values)  # rounded, so a JSON cache is exact
    rebuilt = EmbeddingKnowledge.from_tables(json.loads(json.dumps(tables)))
    assert knowledge.room_object_table(rebuilt)[2].tolist() == (
        knowledge.room_object_table(embedding)[2].tolist()
    )
    assert rebuilt.room_given_objects(["sofa", "tv_monitor"]) == embedding.room_given_objects(
        ["sofa", "tv_monitor"]
    )
    path = tmp_path / "knowledge" / "embedding.json"
    path.parent.mkdir()
    path.write_text(json.dumps(tables))
    cached = make_knowledge("embedding", get_preset("tiny"), cache_dir=path.parent)
    assert cached.room_given_objects(["bed"]) == embedding.room_given_objects(["bed"])


def test_embedding_encodes_deterministically_and_keeps_no_model(embedding):
    fresh = EmbeddingKnowledge()  # model=None: loads the packaged model itself
    assert fresh.tables() == embedding.tables()
    import torch  # already loaded by the model

    assert not any(isinstance(v, torch.nn.Module) for v in vars(fresh).values())


def test_embedding_cache_is_written_once_then_read(model, tmp_path, monkeypatch):
    monkeypatch.setattr(knowledge_embedding, "load_embedding_model", lambda: model)
    path = tmp_path / "knowledge" / "embedding.json"
    built = EmbeddingKnowledge.cached(path)
    assert json.loads(path.read_text()) == built.tables()

    def no_model():
        raise AssertionError("the cache should have been read")

    monkeypatch.setattr(knowledge_embedding, "load_embedding_model", no_model)
    assert EmbeddingKnowledge.cached(path).tables() == built.tables()
    path.write_text("{not json")
    with pytest.raises(ValueError, match="embedding.json: not valid JSON"):
        EmbeddingKnowledge.cached(path)


def test_prompt_agreement_measures_another_wording(model, embedding):
    default = knowledge_embedding.prompt_agreement(
        model, "a house with a {o}", "a house with a {r}"
    )
    assert default == knowledge.agreement_with_prior(embedding)
    bare = knowledge_embedding.prompt_agreement(model, "a {o}", "a {r}")
    assert bare["room_rho"] < default["room_rho"]  # 0.32 vs 0.55 (knowledge_embedding's table)


def test_embedding_cache_refuses_stale_or_broken_tables(embedding):
    other = KnowledgeConfig(object_template="a {o}")
    with pytest.raises(ValueError, match="field 'object_template' is 'a house with a {o}'"):
        EmbeddingKnowledge.from_tables(embedding.tables(), other)
    short = embedding.tables() | {"object_room_similarity": [[0.5] * 9] * 20}
    with pytest.raises(ValueError, match="'object_room_similarity' must be a finite"):
        EmbeddingKnowledge.from_tables(short)
    with pytest.raises(ValueError, match="must be a mapping"):
        EmbeddingKnowledge.from_tables([1, 2])


def test_embedding_temperature_sharpens_the_posterior(embedding):
    tables = embedding.tables()
    sharp = EmbeddingKnowledge.from_tables(tables, KnowledgeConfig(temperature=0.02))
    assert max(sharp.room_given_objects(["bed"]).values()) > max(
        embedding.room_given_objects(["bed"]).values()
    )
    empty = embedding.room_given_objects([])
    assert list(empty.values()) == pytest.approx([1 / 9] * 9)  # the model knows no frequencies


def test_embedding_agrees_with_the_prior_better_than_chance(embedding):
    numbers = knowledge.agreement_with_prior(embedding)
    # Chance: top-1 1/9 = 0.11, rho 0. Measured: top-1 0.81, room rho 0.55, relevance rho 0.46.
    assert numbers["room_top1"] >= 0.7
    assert numbers["room_rho"] >= 0.4 and numbers["relevance_rho"] >= 0.3


def test_queries_are_table_lookups(source):
    # answers come from the four tables, held as plain lists (speed: benchmarks/)
    bed, cushion, sofa = (layout.CATEGORIES[c].id for c in ("bed", "cushion", "sofa"))
    assert isinstance(source._presence, list) and isinstance(source._relevance, list)
    assert source.target_in_room("bed", "bedroom") == source._presence[ROOMS.index("bedroom")][bed]
    assert source.relevance("cushion", "sofa") == source._relevance[cushion][sofa]


# ---- choosing a source --------------------------------------------------------------------------
def test_make_knowledge_builds_each_source_and_rejects_unknown_names():
    tiny = get_preset("tiny")
    assert make_knowledge("prior", tiny).name == "prior"
    assert make_knowledge("cooccurrence", tiny).name == "cooccurrence"
    with pytest.raises(ValueError, match="'llm'; allowed values: cooccurrence, embedding, prior$"):
        make_knowledge("llm", tiny)


def test_knowledge_does_not_import_the_embedding_source():
    import ast

    tree = ast.parse(open(knowledge.__file__, encoding="utf-8").read())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert "clcot_kit.hcot.knowledge_embedding" not in imported
    assert not any(m and m.startswith("clcot_kit.hcot.answerers") for m in imported)


def test_prior_floor_is_checked():
    with pytest.raises(ValueError, match="prior_floor must be in"):
        PriorKnowledge(KnowledgeConfig(prior_floor=0.0))
    looser = PriorKnowledge(KnowledgeConfig(prior_floor=0.2))
    assert (
        looser.room_given_objects(["bed"])["bedroom"]
        < PriorKnowledge().room_given_objects(["bed"])["bedroom"]
    )
    assert math.isclose(sum(looser.room_given_objects(["bed"]).values()), 1.0)
