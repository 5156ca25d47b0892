"""The multi-turn policy: parsing and fallback counts on a scripted fake model, the KV cache
against full recomputation, batched rows against single rows, the fast decoding path against the
model's own forward (and a LoRA model against its merged copy), a batched closed-loop run, and
the blocked-step marks of the history line."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from clcot_kit.core.actions import ACTION_NAMES, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT
from clcot_kit.core.config import PolicyConfig, get_preset
from clcot_kit.training import decoding, stages
from clcot_kit.training.chat import BLOCKED, action_token_ids, questions
from clcot_kit.training.model import build_vlm, pixel_values
from clcot_kit.training.policy import (
    ChainPolicy,
    ChainSlots,
    Decision,
    classify_action,
    run_batched,
)
from clcot_kit.training.tokenizer import build_tokenizer, build_vocabulary

PRESET = get_preset("tiny")
WORDS = ["I see a sofa on the left", "explore another room", "maybe", *ACTION_NAMES]


@pytest.fixture(scope="module")
def tok():
    return build_tokenizer(build_vocabulary(WORDS + questions("hcot", "sofa")))


class ScriptedModel(torch.nn.Module):
    """Emits a fixed token script per row: one token each time a row is fed real tokens."""

    def __init__(self, config, scripts: list[list[int]]):
        super().__init__()
        self.config, self.scripts = config, scripts
        self.at = [0] * len(scripts)
        self.vocab = config.text_config.vocab_size

    def forward(self, input_ids, attention_mask, **kwargs):
        width = input_ids.shape[1]
        fed = attention_mask[:, -width:].sum(dim=1)
        logits = torch.zeros((len(input_ids), 1, self.vocab))
        for i in range(len(input_ids)):
            if fed[i] > 0:
                logits[i, 0, self.scripts[i][self.at[i]]] = 1.0
                self.at[i] += 1
        return SimpleNamespace(logits=logits, cache=None)


def _script(tok, answers: list[str]) -> list[int]:
    end = tok.convert_tokens_to_ids("<|im_end|>")
    out = []
    for a in answers:
        out += tok.encode(a, add_special_tokens=False) + [end]
    return out


def test_parsing_fallback_and_cut_answers_are_counted(tok):
    config = build_vlm(PRESET.vlm, tok).config
    chain = ["I see a sofa on the left", "maybe", "maybe", "maybe", "explore another room"]
    long = " ".join(["maybe"] * 50)
    scripts = [
        _script(tok, [*chain, "turn_right"]),
        _script(tok, [*chain, "maybe"]),  # no action named: the fallback
        _script(tok, [long, *chain[1:], "stop"]),  # the first answer is cut at 40 tokens
    ]
    scripts[2] = _script(tok, [" ".join(["maybe"] * 40)]) + scripts[2][51:]
    policy = ChainPolicy(ScriptedModel(config, scripts), tok, "hcot", 2, PolicyConfig())
    frames = np.zeros((3, 64, 64, 3), np.uint8)
    out = policy.act(frames, ["sofa", "sofa", "sofa"], [[1], [], [2, 2, 2]])
    assert [d.action for d in out] == [TURN_RIGHT, TURN_LEFT, 0]
    assert [d.parsed for d in out] == [True, False, True]
    assert policy.counts == {"steps": 3, "unparsed": 1, "cut answers": 1}
    assert out[0].conversation[1]["value"] == "I see a sofa on the left"
    assert (
        out[0]
        .conversation[0]["value"]
        .startswith("<image>\nYour last 2 actions: none, move_forward.")
    )
    assert out[1].conversation[-2]["value"].startswith("Which action do you take now?")
    assert len(out[0].conversation) == 12


def _random_model(tok):
    model = build_vlm(PRESET.vlm, tok)
    torch.manual_seed(1)
    for p in model.parameters():
        p.data.normal_(0.0, 0.5)  # varied greedy tokens, so any cache error shows
    return model


def test_the_cache_gives_what_full_recomputation_gives(tok):
    model = _random_model(tok)
    exact = PolicyConfig(max_answer_tokens=12, cache_dtype="float32")  # as the model computes
    policy = ChainPolicy(model, tok, "hcot", 2, exact)
    assert policy.direct  # the fast path (decoding.CachedRows)
    frame = np.random.default_rng(0).integers(0, 255, (1, 64, 64, 3), dtype=np.uint8)
    got = policy.act(frame, ["sofa"], [[1, 3]])[0]
    ids = policy.first_prompt("sofa", [1, 3])
    pv = pixel_values(frame, 64)
    want = []
    with torch.no_grad():
        for _ in range(12):
            nxt = int(
                model(input_ids=torch.tensor([ids + want]), pixel_values=pv).logits[0, -1].argmax()
            )
            if nxt == policy.end:
                break
            want.append(nxt)
    assert got.conversation[1]["value"] == tok.decode(want, skip_special_tokens=True).strip()


@pytest.mark.parametrize("direct", [True, False])
def test_batched_rows_answer_as_single_rows(tok, direct):
    config = PolicyConfig(max_answer_tokens=8)
    policy = ChainPolicy(_random_model(tok), tok, "hcot", 3, config, direct=direct)
    frames = np.random.default_rng(2).integers(0, 255, (3, 64, 64, 3), dtype=np.uint8)
    # a target of three words: prompts and chunks of other lengths, so rows are left-padded
    targets, past = ["sofa", "chest of drawers", "sofa"], [[1, 1, 2], [], [5]]
    batch = policy.act(frames, targets, past)
    for i in range(3):
        assert policy.act(frames[i : i + 1], targets[i : i + 1], past[i : i + 1])[0] == batch[i]


def test_the_fast_path_gives_the_logits_of_the_models_own_forward(tok):
    """decoding.CachedRows (own cache, the decoder written out, rows that ended leaving the decode
    steps) against decoding.Rows (the model's own forward and cache), fed the same tokens."""
    model = decoding.inference_copy(_random_model(tok))
    pad, end = tok.pad_token_id, tok.convert_tokens_to_ids("<|im_end|>")
    fast = decoding.CachedRows(model, decoding.Decoder(model), 4, pad, end, capacity=120)
    slow = decoding.Rows(model, 4, pad, end)
    policy = ChainPolicy(model, tok, "hcot", 2)
    targets = ["sofa", "chest of drawers", "bed", "tv monitor"]
    prompts = [policy.first_prompt(t, h) for t, h in zip(targets, [[1], [], [2], [5]], strict=True)]
    assert len({len(p) for p in prompts}) > 1  # left padding in the prefill
    frames = np.random.default_rng(3).integers(0, 255, (4, 64, 64, 3), dtype=np.uint8)
    fed = [(p.feed(prompts, pixel_values(frames, 64))) for p in (fast, slow)]
    torch.testing.assert_close(*fed)
    assert fast.slots_read == 4 * fast.length  # the prefill: every row reads every slot
    live = torch.ones(4, dtype=torch.bool)
    for step in range(8):
        live[[0, 2, 3]] = step < 3  # then one live row of four: the fast path narrows
        tokens, before = fed[0].argmax(dim=-1), fast.slots_read
        fed = [p.step(tokens, live) for p in (fast, slow)]
        torch.testing.assert_close(fed[0][live], fed[1][live])
        assert fast.slots_read - before == (4 if step < 3 else 1) * fast.length
    assert fast.rows is not None and len(fast.rows) == 1
    cut = np.array([False, True, False, False])
    chunks = [policy.chunks(t)[0] for t in targets]
    fed = [p.feed(chunks, closing=cut) for p in (fast, slow)]  # every row again
    torch.testing.assert_close(*fed)
    fed = [p.step(fed[0].argmax(dim=-1), torch.ones(4, dtype=torch.bool)) for p in (fast, slow)]
    torch.testing.assert_close(*fed)


@torch.no_grad()
def test_a_bfloat16_cache_halves_the_bytes_and_keeps_the_logits_to_its_rounding(tok):
    model = decoding.inference_copy(_random_model(tok))
    pad, end = tok.pad_token_id, tok.convert_tokens_to_ids("<|im_end|>")
    rows = {d: decoding.CachedRows(model, decoding.Decoder(model), 2, pad, end, capacity=60,
                                   dtype=d) for d in (torch.float32, torch.bfloat16)}  # fmt: skip
    policy = ChainPolicy(model, tok, "hcot", 2)
    prompts = [policy.first_prompt("sofa", [1]), policy.first_prompt("bed", [])]
    pv = pixel_values(np.random.default_rng(5).integers(0, 255, (2, 64, 64, 3), np.uint8), 64)
    fed = {d: r.feed(prompts, pv) for d, r in rows.items()}
    for _ in range(4):  # decode steps through the written-out decoder
        tokens = fed[torch.float32].argmax(dim=-1)
        fed = {d: r.step(tokens, torch.ones(2, dtype=torch.bool)) for d, r in rows.items()}
    full, half = fed[torch.float32], fed[torch.bfloat16]
    assert half.dtype == torch.float32 and not rows[torch.bfloat16].upcast
    error = float((full - half).abs().max() / full.abs().max())
    assert 0 < error < 0.02  # rounded (not equal), and by about bfloat16's 2^-8, not more
    sizes = [sum(b.nbytes for b in r.store) for r in rows.values()]
    assert sizes[1] * 2 == sizes[0]


def test_the_cache_dtype_is_checked(tok):
    with pytest.raises(ValueError, match="cache_dtype 'float16': allowed bfloat16, float32"):
        ChainPolicy(_random_model(tok), tok, "hcot", 2, PolicyConfig(cache_dtype="float16"))


def test_a_lora_model_acts_as_its_merged_copy(tok):
    model = stages.add_lora(_random_model(tok), PRESET.finetune)
    for name, p in model.named_parameters():
        if "lora_B" in name:  # B starts at zero: without this merging would change nothing
            p.data.normal_(0.0, 0.5)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    config = PolicyConfig(max_answer_tokens=8, cache_dtype="float32")
    fast = ChainPolicy(model, tok, "hcot", 2, config)
    slow = ChainPolicy(model, tok, "hcot", 2, config, direct=False)
    assert fast.direct and not slow.direct
    frames = np.random.default_rng(4).integers(0, 255, (3, 64, 64, 3), dtype=np.uint8)
    args = frames, ["sofa", "bed", "sofa"], [[1], [], [2, 3]]
    assert fast.act(*args) == slow.act(*args)
    after = model.state_dict()  # the caller's model: still its adapters, unmerged
    assert after.keys() == before.keys() and all(torch.equal(after[k], before[k]) for k in after)


class _OnlyObservation:
    """An env wrapper whose observations record which keys the policy reads."""

    def __init__(self, env, seen):
        self.env, self.seen, self.unwrapped = env, seen, env.unwrapped

    def _wrap(self, obs):
        return _Recording(obs, self.seen)

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        return self._wrap(obs), info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return self._wrap(obs), r, term, trunc, info


class _Recording(dict):
    def __init__(self, obs, seen):
        super().__init__(obs)
        self.seen = seen

    def __getitem__(self, key):
        self.seen.add(key)
        return super().__getitem__(key)


def test_a_batched_run_plays_every_episode_from_observations_only(tok):
    from clcot_kit.sim.env import ObjectNavEnv
    from clcot_kit.sim.house import scene_ids
    from clcot_kit.sim.world import sample_episodes

    episodes = sample_episodes(PRESET, scene_ids(PRESET.splits)["val"][:1], 3, 0, prefix="v_")
    config = build_vlm(PRESET.vlm, tok).config
    turn = _script(tok, ["maybe"] * 5 + ["turn_left"]) * 200
    seen: set[str] = set()
    policy = ChainPolicy(ScriptedModel(config, [turn] * 2), tok, "hcot", 1)
    make = lambda: _OnlyObservation(ObjectNavEnv(preset=PRESET, split="val"), seen)  # noqa: E731
    policy.model.at = [0, 0]
    trajectories, chains = run_batched(make, _Rebatching(policy), episodes, 2, progress=False)
    assert [t.episode.episode_id for t in trajectories] == [e.episode_id for e in episodes]
    assert all(
        set(t.actions) == {TURN_LEFT} and len(t.actions) == PRESET.task.max_steps
        for t in trajectories
    )
    assert seen == {"rgb", "objectgoal"}
    assert len(chains[0]) == PRESET.task.max_steps and chains[0][0].parsed


class _Rebatching:
    """Gives the scripted model one script row per live environment."""

    def __init__(self, policy):
        self.policy, self.blocked_step = policy, policy.blocked_step

    def act(self, frames, targets, histories):
        model = self.policy.model
        model.scripts, model.at = [model.scripts[0]] * len(targets), [0] * len(targets)
        return self.policy.act(frames, targets, histories)


class _ForwardRecorder:
    """A stand-in ChainPolicy: always move_forward; records the histories it is given."""

    blocked_step = 0.25

    def __init__(self):
        self.histories = []

    def act(self, frames, targets, histories):
        self.histories.append([list(h) for h in histories])
        return [Decision(MOVE_FORWARD, [], True) for _ in targets]


def test_the_slots_mark_a_forward_step_that_did_not_move_as_blocked():
    recorder = _ForwardRecorder()
    slots = ChainSlots(recorder, keep_chains=0)
    slots.start(2)
    slots.reset_slot(0, 0)
    slots.reset_slot(1, 1)
    frame, goal = np.zeros((4, 4, 3), np.uint8), np.array([0])
    walk = [[0.0, 0.0], [0.25, 0.0], [0.25, 0.0], [0.3, 0.0]]  # moved, blocked, short (0.05 m)
    for gps in walk:
        obs = [{"rgb": frame, "objectgoal": goal, "gps": np.array(g)} for g in (gps, [0.0, 0.0])]
        slots.act_slots(obs, [0, 1])
    assert recorder.histories[-1][0] == [MOVE_FORWARD, BLOCKED, BLOCKED]
    assert recorder.histories[-1][1] == [BLOCKED, BLOCKED, BLOCKED]  # never moved
    recorder.blocked_step = None  # a policy trained without the mark sees plain actions
    slots.act_slots(obs, [0, 1])
    assert recorder.histories[-1][0] == [MOVE_FORWARD, BLOCKED, BLOCKED, MOVE_FORWARD]


def test_the_classify_readout_takes_the_best_action_token_and_never_falls_back(tok):
    ids = action_token_ids(tok)
    logits = torch.zeros((2, len(tok)))
    logits[0, tok.convert_tokens_to_ids("maybe")] = 9.0  # the text answer would not parse
    logits[0, ids[TURN_RIGHT]], logits[1, ids[MOVE_FORWARD]] = 2.0, 1.0
    assert classify_action(logits, ids) == [[ids[TURN_RIGHT]], [ids[MOVE_FORWARD]]]
    config = build_vlm(PRESET.vlm, tok).config
    chain = ["I see a sofa on the left", "maybe", "maybe", "maybe", "explore another room"]
    script = _script(tok, [*chain, "turn_right"])
    policy = ChainPolicy(ScriptedModel(config, [script]), tok, "hcot", 2,
                         PolicyConfig(action_readout="classify"))  # fmt: skip
    out = policy.act(np.zeros((1, 64, 64, 3), np.uint8), ["sofa"], [[]])
    assert out[0].action == TURN_RIGHT and out[0].parsed and policy.counts["unparsed"] == 0
    with pytest.raises(ValueError, match="action_readout 'vote': allowed parse, classify"):
        ChainPolicy(ScriptedModel(config, [script]), tok, "hcot", 2,
                    PolicyConfig(action_readout="vote"))  # fmt: skip


def test_two_worker_processes_play_as_one_process(tok):
    from dataclasses import replace
    from functools import partial

    from clcot_kit.sim.env import ObjectNavEnv
    from clcot_kit.sim.house import scene_ids
    from clcot_kit.sim.world import sample_episodes

    preset = get_preset("tiny", task=replace(PRESET.task, max_steps=8))
    episodes = sample_episodes(preset, scene_ids(preset.splits)["val"][:1], 4, 0, prefix="v_")
    make = partial(ObjectNavEnv, preset=preset, split="val")  # pickles: workers build their own
    played = {}
    for workers in (1, 2):
        config = PolicyConfig(max_answer_tokens=4, action_readout="classify")  # varied actions
        policy = ChainPolicy(_random_model(tok), tok, "hcot", 2, config)
        played[workers] = (*run_batched(make, policy, episodes, 2, 3, False, workers),
                           policy.counts)  # fmt: skip
    (one, one_chains, one_counts), (two, two_chains, two_counts) = played[1], played[2]
    assert [t.episode.episode_id for t in two] == [e.episode_id for e in episodes]
    assert [t.actions for t in two] == [t.actions for t in one]
    assert len({tuple(t.actions) for t in one}) > 1  # the episodes differ: the order is checked
    assert two_chains == one_chains and len(two_chains) == 3  # from both workers' shares
    assert two_counts == one_counts and two_counts["steps"] == sum(len(t.actions) for t in one)


def test_a_policy_through_the_models_own_forward_stays_in_its_process(tok):
    import pickle

    policy = ChainPolicy(_random_model(tok), tok, "hcot", 2, direct=False)
    with pytest.raises(TypeError, match="play it with workers=1"):
        pickle.dumps(policy)
