"""The learnability study's parts on synthetic data: what each one must get right.

A label that is a function of the previous action must be learned by the +actions model and not
by the frame-only one; history is padded at the episode start; the closed-loop wrapper feeds the
model what the table would, from the observation only; the same seed gives the same predictions.
A label that is a function of depth is learned only with the depth channel.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from matplotlib.figure import Figure

import clcot_kit as ck
from clcot_kit.core import layout
from clcot_kit.core.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from clcot_kit.hcot.qa import Sample
from clcot_kit.sim.agents import outcome_records, run_episodes
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.training import learnability as lb
from clcot_kit.training import learnability_models as lm
from clcot_kit.training import plots

SIZE = 8
FAST = lm.TrainConfig(epochs=3, batch_size=64, lr=1e-2)


def synthetic_table(n: int = 600, seed: int = 0) -> lb.StudyTable:
    """Noise frames; the label is a fixed function of the previous action (NONE -> forward)."""
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, 256, (n + 1, 3, SIZE, SIZE), dtype=np.uint8)
    frames[-1] = 0
    prev = rng.integers(0, 4, (n, lb.K_MAX))
    rule = np.array([MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, STOP])
    index = np.concatenate([np.arange(n)[:, None], np.full((n, lb.K_MAX), n)], axis=1)
    return lb.StudyTable(
        frames=frames,
        frame_index=index,
        prev_actions=prev,
        targets=rng.integers(0, 5, n),
        labels=rule[prev[:, 0]],
        scenes=np.array([f"house_{i % 6:03d}" for i in range(n)], dtype=object),
        demo_ids=np.array([f"demo_{i // 30}" for i in range(n)], dtype=object),
        steps=np.arange(n) % 30,
        chain=[[] for _ in range(n)],
        vocab=["w"],
    )


@pytest.fixture(scope="module")
def study():
    table = synthetic_table()
    train, held = lb.split_by_scene(table, lb.held_out_scenes(table.scenes, 2))
    return table, train, held


def test_history_is_padded_with_none_and_the_black_frame_at_episode_start():
    assert lb.history([1, 2, 3, 1], step=2, k=4) == [2, 1, lb.NONE, lb.NONE]
    assert lb.history([1, 2], step=0, k=2) == [lb.NONE, lb.NONE]
    assert lb.frame_history(offset=10, step=1, pad=99, k=3) == [11, 10, 99, 99]


def _sample(demo_id: str, step: int, action: int, answers: list[str]) -> Sample:
    turns = [{"from": "human", "value": "<image>\nq"}]
    for a in answers:
        turns += [{"from": "gpt", "value": a}, {"from": "human", "value": "q"}]
    return Sample(
        sample_id=f"{demo_id}_s{step:04d}", variant="hcot", image="x.png", target="sofa",
        action=action, conversation=turns[:-1], confidence=1.0, alignment="agree",
        detection_certainty=1.0, suggestion="", hallucinated=False, correct={},
        provenance={"demo_id": demo_id, "scene": "house_000", "step": step},
    )  # fmt: skip


def test_table_rows_take_the_demos_history_and_the_chain_without_the_action():
    actions = {"a": [2, 1, 3, 0], "b": [1, 0]}
    frames = np.zeros((4 + 1 + 2 + 1 + 1, 3, SIZE, SIZE), np.uint8)  # a: 5 poses, b: 3, pad
    offsets = {"a": 0, "b": 5}
    samples = [
        _sample("a", 2, 3, ["I see a bed.", "turn_right"]),
        _sample("b", 0, 1, ["nothing 0.25", "move_forward"]),
    ]
    table = lb.table_from_samples(samples, frames, offsets, actions)
    pad = len(frames) - 1
    assert table.prev_actions[0, :3].tolist() == [1, 2, lb.NONE]
    assert table.frame_index[0, :4].tolist() == [2, 1, 0, pad]
    assert table.prev_actions[1].tolist() == [lb.NONE] * lb.K_MAX
    assert table.frame_index[1, :2].tolist() == [5, pad]
    assert "turn_right" not in table.vocab and {"bed", "0.25"} <= set(table.vocab)
    assert table.targets.tolist() == [layout.category_id("sofa")] * 2
    with pytest.raises(ValueError, match="label 2 but the demo did 3"):
        lb.table_from_samples([_sample("a", 2, 2, ["x", "y"])], frames, offsets, actions)


def test_downsample_is_the_rounded_block_mean():
    rgb = np.random.default_rng(1).integers(0, 256, (2, 64, 64, 3), dtype=np.uint8)
    want = np.rint(rgb.reshape(2, 16, 4, 16, 4, 3).astype(np.float64).mean(axis=(2, 4)))
    assert np.array_equal(lb.downsample(rgb, 16), np.moveaxis(want, -1, 1).astype(np.uint8))
    with pytest.raises(ValueError, match="multiple"):
        lb.downsample(rgb[:, :60], 16)


def test_split_is_by_scene():
    table = synthetic_table(60)
    held_scenes = lb.held_out_scenes(table.scenes, 2)
    assert held_scenes == ("house_004", "house_005")
    train, held = lb.split_by_scene(table, held_scenes)
    assert not set(table.scenes[train]) & set(table.scenes[held])
    assert len(train) + len(held) == 60


def test_history_label_is_learned_with_actions_and_not_from_the_frame(study):
    table, train, held = study
    majority = lb.majority_class(table.labels[train])
    reports = {}
    for inputs in (lm.InputSet("frame"), lm.InputSet("+actions", k_actions=2)):
        model = lm.fit(table, train, inputs, FAST)
        pred = lm.predict(model, table, held).argmax(1)
        reports[inputs.name] = lb.class_report(
            table.labels[held], pred, table.demo_ids[held], majority
        )
    base = reports["frame"].majority_accuracy
    assert base < 0.35
    assert reports["+actions"].accuracy > 0.95
    assert np.nanmin(reports["+actions"].recall) > 0.9
    assert reports["frame"].accuracy < base + 0.1


def test_same_seed_same_predictions_and_save_load_keeps_them(study, tmp_path):
    table, train, held = study
    inputs = lm.InputSet("+actions+frames", k_actions=1, k_frames=1)
    cfg = lm.TrainConfig(epochs=1)
    a, b = lm.fit(table, train, inputs, cfg), lm.fit(table, train, inputs, cfg)
    pa = lm.predict(a, table, held)
    assert np.array_equal(pa, lm.predict(b, table, held))
    other = lm.predict(lm.fit(table, train, inputs, lm.TrainConfig(epochs=1, seed=1)), table, held)
    assert not np.array_equal(pa, other)
    loaded = lm.load_classifier(lm.save_classifier(a, tmp_path / "m.pt"))
    assert np.array_equal(pa, lm.predict(loaded, table, held))


def test_lookup_learns_the_rule_and_falls_back_to_the_majority(study):
    table, train, held = study
    look = lb.LookupBaseline(1).fit(table.prev_actions[train], table.labels[train])
    assert np.mean(look.predict(table.prev_actions[held]) == table.labels[held]) == 1.0
    assert look.predict(np.array([[lb.NONE]]))[0] == lb.majority_class(table.labels[train])


def test_class_report_counts_per_class():
    y = np.array([1, 1, 1, 2, 2, 0])
    p = np.array([1, 1, 2, 2, 1, 1])
    rep = lb.class_report(y, p, np.array(list("aabbcc")), majority=1)
    assert rep.confusion[1].tolist() == [0, 2, 1, 0, 0, 0] and rep.confusion.sum() == 6
    assert rep.accuracy == pytest.approx(3 / 6) and rep.majority_accuracy == pytest.approx(3 / 6)
    assert rep.recall[:3].tolist() == pytest.approx([0.0, 2 / 3, 0.5])
    assert rep.precision[1] == pytest.approx(2 / 4) and np.isnan(rep.precision[0])
    assert np.isnan(rep.recall[3]) and rep.balanced_accuracy == pytest.approx((2 / 3 + 0.5) / 3)
    assert rep.accuracy_low <= rep.accuracy <= rep.accuracy_high


class _Watched(dict):
    """An observation that records which keys were read."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.read: set[str] = set()

    def __getitem__(self, key):
        self.read.add(key)
        return super().__getitem__(key)


class _Untouchable(dict):
    """An `info` holding simulator truth that must never be read."""

    def __getitem__(self, key):
        raise AssertionError(f"the policy read info[{key!r}]")

    get = __getitem__


def test_policy_reads_only_the_observation_and_feeds_what_the_table_would():
    inputs = lm.InputSet("+actions+frames", k_actions=2, k_frames=2)
    torch.manual_seed(0)
    model = lm.Classifier(lm.LearnabilityNet(inputs, SIZE).eval(), inputs, SIZE, 0)
    seen: list[dict] = []
    model.net.register_forward_pre_hook(lambda _m, args: seen.append(args[0]))
    policy = lm.ClassifierPolicy(model)
    rng = np.random.default_rng(0)
    obs_list = [
        _Watched({"rgb": rng.integers(0, 256, (4 * SIZE, 4 * SIZE, 3), dtype=np.uint8),
                  "depth": None, "gps": None, "compass": None,
                  "objectgoal": np.array([3], np.int64)})
        for _ in range(3)
    ]  # fmt: skip
    policy.reset(None)
    acts = [policy.act(o, _Untouchable()) for o in obs_list]
    assert all(o.read <= set(lm.OBS_KEYS) for o in obs_list)
    small = lb.downsample(np.stack([o["rgb"] for o in obs_list]), SIZE)
    # the table's step 2 of a demo of these frames and actions
    frames = np.concatenate([small, np.zeros((1, 3, SIZE, SIZE), np.uint8)])
    want = lm.encode(
        frames[lb.frame_history(0, 2, 3, 2)][None], np.array([3]),
        np.array([lb.history(acts, 2, 2)]), None,
    )  # fmt: skip
    for key in ("frames", "targets", "prev_actions"):
        assert torch.equal(seen[2][key], want[key]), key
    assert seen[0]["prev_actions"].tolist() == [[lb.NONE, lb.NONE]]
    assert not seen[0]["frames"][0, 3:].add(0.5).any()  # black padding frames at the start
    policy.reset(None)
    assert [len(h) for h in policy.slots[0]] == [0, 0]


def test_chain_has_no_closed_loop_policy_and_forward_never_stops():
    inputs = lm.InputSet("+chain", chain=True)
    model = lm.Classifier(lm.LearnabilityNet(inputs, SIZE, 5), inputs, SIZE, 5)
    with pytest.raises(ValueError, match="annotator"):
        lm.ClassifierPolicy(model)
    forward = lm.ForwardPolicy()
    forward.reset(None)
    assert {forward.act(_Watched(), _Untouchable()) for _ in range(20)} == {MOVE_FORWARD}


def test_lookup_policy_acts_on_its_own_history(study):
    table, train, _ = study
    look = lb.LookupBaseline(1).fit(table.prev_actions[train], table.labels[train])
    policy = lm.LookupPolicy(look)
    runs = []
    for _ in range(2):
        policy.reset(None)
        runs.append([policy.act(_Watched(), _Untouchable()) for _ in range(4)])
    # NONE is never seen: the majority first, then the rule applied to its own last action
    rule = {STOP: MOVE_FORWARD, MOVE_FORWARD: TURN_LEFT, TURN_LEFT: TURN_RIGHT, TURN_RIGHT: STOP}
    first = lb.majority_class(table.labels[train])
    assert runs[0] == runs[1] == [first, rule[first], rule[rule[first]], rule[rule[rule[first]]]]


def test_plots_draw_one_panel_per_predictor(study):
    table, _, held = study
    y = table.labels[held]
    reps = {n: lb.class_report(y, np.roll(y, s), table.demo_ids[held], 1)
            for n, s in (("a", 0), ("b", 1), ("c", 5))}  # fmt: skip
    fig = plots.plot_confusions(reps)
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    assert "acc 1.000" in fig.axes[0].get_title()
    bars = plots.plot_accuracy(reps)
    assert isinstance(bars, Figure) and len(bars.axes[0].patches) == 6


def test_lockstep_closed_loop_gives_what_run_episodes_gives():
    preset = ck.get_preset("tiny")
    preset = replace(preset, task=replace(preset.task, max_steps=12))
    env = ObjectNavEnv(preset, split="val")
    episodes = []
    for seed in range(3):
        env.reset(seed=seed)
        episodes.append(env.episode)
    inputs = lm.InputSet("+actions+frames", k_actions=2, k_frames=1)
    torch.manual_seed(3)
    size = preset.camera.height // 4
    net = lm.LearnabilityNet(inputs, size).eval()
    with torch.no_grad():
        net.head[-1].bias[STOP] = -1e3  # never stop: every episode runs its 12 steps
    policy = lm.ClassifierPolicy(lm.Classifier(net, inputs, size, 0))
    one_by_one = outcome_records(run_episodes(env, policy, episodes, progress=False))
    lockstep = lm.closed_loop(preset, policy, episodes, n_envs=2)
    assert lockstep == one_by_one and [r["steps"] for r in lockstep] == [12] * 3


def test_observed_frames_add_depth_as_a_byte_of_the_block_mean():
    rng = np.random.default_rng(2)
    obs = [
        {"rgb": rng.integers(0, 256, (32, 32, 3), dtype=np.uint8),
         "depth": rng.uniform(0.5, 6.0, (32, 32, 1)).astype(np.float32)}
        for _ in range(2)
    ]  # fmt: skip
    rgb_only = lb.observed_frames(obs, SIZE, depth=False)
    both = lb.observed_frames(obs, SIZE, depth=True)
    assert rgb_only.shape == (2, 3, SIZE, SIZE) and both.shape == (2, 4, SIZE, SIZE)
    np.testing.assert_array_equal(both[:, :3], rgb_only)
    mean = np.stack([o["depth"][..., 0] for o in obs]).reshape(2, SIZE, 4, SIZE, 4).mean((2, 4))
    want = np.rint(np.clip(mean / lb.DEPTH_RANGE, 0, 1) * 255)
    assert np.abs(both[:, 3].astype(int) - want).max() <= 1  # float32 sums against float64


def depth_table(n: int = 600, seed: int = 0) -> lb.StudyTable:
    """Noise colour; the label is forward when the frame's depth is far, turn_left when near."""
    table = synthetic_table(n, seed)
    rng = np.random.default_rng(seed + 1)
    near = rng.random(n + 1) < 0.5
    depth = np.where(near, 20, 200)[:, None, None, None] + rng.integers(
        0, 30, (n + 1, 1, SIZE, SIZE)
    )
    frames = np.concatenate([table.frames, depth.astype(np.uint8)], axis=1)
    frames[-1] = 0
    labels = np.where(near[:n], TURN_LEFT, MOVE_FORWARD)
    return replace(table, frames=frames, labels=labels)


def test_a_depth_rule_is_learned_with_depth_and_not_from_colour():
    table = depth_table()
    train, held = lb.split_by_scene(table, lb.held_out_scenes(table.scenes, 2))
    accuracy = {}
    for inputs in (lm.InputSet("frame"), lm.InputSet("frame+depth", depth=True)):
        model = lm.fit(table, train, inputs, FAST)
        pred = lm.predict(model, table, held).argmax(1)
        accuracy[inputs.name] = float(np.mean(pred == table.labels[held]))
    assert accuracy["frame+depth"] > 0.95
    assert accuracy["frame"] < 0.65


def test_a_depth_input_set_on_an_rgb_table_is_refused_by_name():
    model = lm.fit(depth_table(60), np.arange(60), lm.InputSet("d", depth=True), FAST)
    with pytest.raises(ValueError, match="reads depth.*3 channels.*depth=True"):
        lm.predict(model, synthetic_table(60), np.arange(10))


def test_a_depth_policy_reads_depth_and_feeds_what_the_table_would():
    inputs = lm.InputSet("+frames+depth", k_frames=1, depth=True)
    torch.manual_seed(0)
    model = lm.Classifier(lm.LearnabilityNet(inputs, SIZE).eval(), inputs, SIZE, 0)
    seen: list[dict] = []
    model.net.register_forward_pre_hook(lambda _m, args: seen.append(args[0]))
    policy = lm.ClassifierPolicy(model)
    assert set(policy.reads) == {"rgb", "depth", "objectgoal"}
    rng = np.random.default_rng(3)
    obs_list = [
        _Watched({"rgb": rng.integers(0, 256, (4 * SIZE, 4 * SIZE, 3), dtype=np.uint8),
                  "depth": rng.uniform(0.5, 5.0, (4 * SIZE, 4 * SIZE, 1)).astype(np.float32),
                  "gps": None, "compass": None, "objectgoal": np.array([3], np.int64)})
        for _ in range(2)
    ]  # fmt: skip
    policy.reset(None)
    for o in obs_list:
        policy.act(o, _Untouchable())
    assert all(o.read <= set(policy.reads) for o in obs_list)
    now = lb.observed_frames(obs_list, SIZE, depth=True)
    want = lm.encode(now[[1, 0]][None], np.array([3]), np.zeros((1, 0), np.int64), None)
    assert seen[1]["frames"].shape == (1, 8, SIZE, SIZE)
    assert torch.equal(seen[1]["frames"], want["frames"])
