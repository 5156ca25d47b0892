"""The `reactive-finetune` stage (issue 12, §0's second route with the VLM).

Its data must be the reactive demonstrator's: each sample's action is the action the
demonstrator took at that step, and its frame is on disk. Only successful demonstrations are
kept. The stage writes an adapter that `load_finetuned` reads and the chain policy plays, and a
second run with the same inputs is skipped.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.demos.prior_study import study_episodes
from clcot_kit.training import reactive_vlm as rv
from clcot_kit.training.closed_loop import policy_from_folder

PRESET = ck.get_preset("tiny")


@pytest.fixture(scope="module")
def demos():
    return rv.play_demos(PRESET, study_episodes(PRESET, "train")[:4], progress=False)


def test_the_demonstrations_are_the_reactive_demonstrators(demos):
    again = rv.play_demos(PRESET, [d.episode for d in demos[:2]], progress=False)
    assert [d.actions for d in again] == [d.actions for d in demos[:2]]
    assert {d.demonstrator for d in demos} == {"reactive"}
    assert all(len(d.actions) <= PRESET.task.max_steps for d in demos)


def test_each_sample_carries_the_action_taken_at_its_step(demos, tmp_path):
    samples = rv.annotate_demos(PRESET, ck.run_dir(PRESET), demos, tmp_path, progress=False)
    assert samples
    by_id = {d.demo_id: d for d in demos}
    for s in samples:
        demo = by_id[s.provenance["demo_id"]]
        assert s.action == demo.actions[s.provenance["step"]]
        assert s.target == demo.category
        assert (tmp_path / s.image).is_file()


def test_the_stage_trains_an_adapter_the_policy_plays(tiny_reference, tmp_path):
    """With the blocked marks (the route's setting on small): the stage's whole path, and the
    policy it gives reads blocked steps from gps."""
    run = tmp_path / "tiny"
    shutil.copytree(tiny_reference.root / "tiny", run)
    summary = rv.reactive_finetune(PRESET, run, blocked=True)
    folder = rv.adapter_folder(PRESET, run, history_blocked=True)
    assert folder.name == "hcot-reactive-confidence-h4b"
    assert rv.adapter_folder(PRESET, run).name == "hcot-reactive-confidence-h4"
    outcomes = json.loads((folder / "demos.json").read_text())
    assert summary["successful demos"] == sum(o["success"] for o in outcomes.values()) > 0
    kept = {json.loads(line)["provenance"]["demo_id"]
            for line in (folder / "qa" / "samples.jsonl").read_text().splitlines()}  # fmt: skip
    assert kept <= {k for k, o in outcomes.items() if o["success"]}
    policy = policy_from_folder(PRESET, folder, run)
    assert policy.blocked_step == PRESET.agent.forward_step
    frames = np.zeros((2, PRESET.camera.height, PRESET.camera.width, 3), np.uint8)
    assert len(policy.act(frames, ["sofa", "bed"], [[], [1]])) == 2
    assert "up_to_date" in rv.reactive_finetune(PRESET, run, blocked=True)
