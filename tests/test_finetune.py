"""Stage 1 on a few tiny annotated demonstrations: only LoRA parameters change, a killed run
resumes from its checkpoint, the adapter saves and loads to identical logits (also on a local
checkpoint given as base_model), held-out targets are refused, bad folders are named."""

from __future__ import annotations

import json
from dataclasses import replace
from types import SimpleNamespace

import pytest
import torch
from transformers import TrainerCallback

import clcot_kit as ck
from clcot_kit.core import layout
from clcot_kit.demos.collect import raw_tasks, run_demo
from clcot_kit.demos.files import save_demos
from clcot_kit.hcot.datasets import annotate_folder
from clcot_kit.hcot.qa import load_dataset
from clcot_kit.training import stages
from clcot_kit.training.chat import action_token_ids
from clcot_kit.training.collate import Collator
from clcot_kit.training.examples import demo_actions, qa_examples
from clcot_kit.training.leakage import check_stage1_targets, leaked_samples
from clcot_kit.training.model import build_vlm, image_placeholder
from clcot_kit.training.run import RunSettings, train
from clcot_kit.training.tokenizer import build_tokenizer, build_vocabulary

BASE = ck.get_preset("tiny")
PRESET = replace(
    BASE,
    annotate=replace(BASE.annotate, datasets=("hd70k", "hd35k_c16"), p2="cooccurrence",
                     p3="cooccurrence", l1="cooccurrence"),
    finetune=replace(BASE.finetune, max_steps=6, save_steps=3, batch_size=4, logging_steps=1),
)  # fmt: skip


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A run folder with clean demos and their QA data (the stage's inputs), and a base model."""
    root = tmp_path_factory.mktemp("run")
    human, _ = raw_tasks(PRESET, "train")
    demos = [run_demo(PRESET, t, frames_path=None, max_steps=40) for t in human if not t.planted][
        :4
    ]
    seen = [d for d in demos if d.category in layout.SEEN_CATEGORIES]
    for name in ("hd70k", "hd50k", "hd35k"):
        save_demos(root / "demos" / "clean" / f"{name}.jsonl", demos)
    save_demos(root / "demos" / "clean" / "hd35k_c16.jsonl", seen)
    annotate_folder(PRESET, root / "demos" / "clean", root / "qa", ("hcot",))
    texts = [t["value"] for s in load_dataset(root / "qa", "hcot", "hd70k") for t in s.conversation]
    tok = build_tokenizer(build_vocabulary(texts + ["Your last 4 actions: none"]))
    model = build_vlm(PRESET.vlm, tok)
    model.save_pretrained(root / "base")
    tok.save_pretrained(root / "base")
    return root


def _examples(root, tok, model):
    samples = load_dataset(root / "qa", "hcot", "hd70k")
    actions = demo_actions(sorted((root / "demos" / "clean").glob("*.jsonl")))
    return qa_examples(samples, root / "qa", tok, image_placeholder(model.config), 4, actions,
                       progress=False)  # fmt: skip


def _lora_run(root, folder, callbacks=(), resume=False):
    from clcot_kit.training.model import load_vlm

    model, tok = load_vlm(root / "base")
    examples = _examples(root, tok, model)
    peft_model = stages.add_lora(model, PRESET.finetune)
    settings = RunSettings(6, 4, 1e-2, 0, 0.0, 0, save_steps=3, logging_steps=1)
    result = train(peft_model, examples, settings, folder, tok.pad_token_id, resume=resume,
                   callbacks=callbacks, action_ids=action_token_ids(tok),
                   weighting="confidence")  # fmt: skip
    return peft_model, result


def test_only_lora_parameters_change(root, tmp_path):
    snapshots = {}

    class _Snapshot(TrainerCallback):
        def on_train_begin(self, args, state, control, model=None, **kwargs):
            snapshots.update({k: v.detach().clone() for k, v in model.state_dict().items()})

    model, result = _lora_run(root, tmp_path, callbacks=(_Snapshot(),))
    after = model.state_dict()
    lora = [k for k in after if "lora_" in k]
    assert lora and all(".language_model." in k for k in lora)  # never the vision tower
    assert any(not torch.equal(after[k], snapshots[k]) for k in lora if "lora_B" in k)
    frozen = [k for k in after if "lora_" not in k]
    assert len(frozen) > len(lora)
    assert all(torch.equal(after[k], snapshots[k]) for k in frozen)
    assert result["steps"] == 6 and "action_accuracy" in result["log"][0]


class _Kill(TrainerCallback):
    def on_step_end(self, args, state, control, **kwargs):
        if state.global_step == 5:
            raise KeyboardInterrupt


def test_a_killed_run_resumes_from_its_last_checkpoint(root, tmp_path):
    whole, _ = _lora_run(root, tmp_path / "whole")
    with pytest.raises(KeyboardInterrupt):
        _lora_run(root, tmp_path / "killed", callbacks=(_Kill(),))
    assert (tmp_path / "killed" / "checkpoints" / "checkpoint-3").is_dir()
    resumed, result = _lora_run(root, tmp_path / "killed", resume=True)
    assert result["timing"]["resumed_from"] == "checkpoint-3" and result["steps"] == 6
    a, b = whole.state_dict(), resumed.state_dict()
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a if "lora_" in k)


def test_the_stage_on_a_local_checkpoint_saves_and_loads_identical_logits(root, tmp_path):
    preset = replace(PRESET, finetune=replace(PRESET.finetune, base_model=str(root / "base")))
    run = SimpleNamespace(staging=tmp_path / "adapter", resumed=False)
    run.staging.mkdir()
    summary = stages._finetune(preset, root, run)
    assert (run.staging / "adapter_model.safetensors").is_file()
    assert not (run.staging / "checkpoints").exists()
    assert summary["steps"] == 6 and 0 < summary["trainable"] < summary["parameters"]
    model, tok, cfg = stages.load_finetuned(run.staging)
    assert cfg["history_actions"] == 4 and cfg["base_model"] == str(root / "base")
    examples = _examples(root, tok, model)[:3]
    batch = Collator(tok.pad_token_id, 64)(examples)
    inputs = {k: batch[k] for k in ("input_ids", "attention_mask", "pixel_values")}
    again, _, _ = stages.load_finetuned(run.staging)
    with torch.no_grad():
        assert torch.equal(model(**inputs).logits, again(**inputs).logits)
        base = build_vlm(PRESET.vlm, tok)  # the adapter changes the untrained base's answers
        assert not torch.equal(model(**inputs).logits, base(**inputs).logits)
    log = json.loads((run.staging / "log.json").read_text())
    assert all("train_runtime" not in row for row in log)  # no wall-clock: same bytes per seed


def test_a_mismatched_or_missing_base_is_named(root, tmp_path):
    with pytest.raises(ValueError, match="not a fine-tuned model folder"):
        stages.load_finetuned(tmp_path)
    record = {"base": str(root / "base"), "finetune": {}, "base_config_sha256": "0" * 64}
    (tmp_path / "training.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="trained on another base model"):
        stages.load_finetuned(tmp_path)
    record["base"] = str(tmp_path / "gone")
    (tmp_path / "training.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="is missing"):
        stages.load_finetuned(tmp_path)


def test_a_base_without_the_blocked_word_is_refused_by_name(root):
    cfg = replace(PRESET.finetune, history_blocked=True, base_model=str(root / "base"))
    with pytest.raises(ValueError, match=r"no token for blocked, .*pretrain --force"):
        stages.adapter_inputs(replace(PRESET, finetune=cfg), root, [], root / "qa", {})


def test_no_held_out_category_is_a_stage1_target(root):
    c16 = load_dataset(root / "qa", "hcot", "hd35k_c16")
    assert c16 and not leaked_samples(c16)
    check_stage1_targets(c16, "hd35k_c16")
    every = load_dataset(root / "qa", "hcot", "hd70k")
    fake = replace(every[0], target="bed")
    with pytest.raises(ValueError, match="held-out category 'bed'"):
        check_stage1_targets([*c16, fake], "hd35k_c16")
    check_stage1_targets([fake], "hd70k")  # scene generalisation trains on all 21
    worded = replace(c16[0], conversation=[
        {"from": "human", "value": "<image>\nYou are a robot searching a house for a toilet."},
        *c16[0].conversation[1:]])  # fmt: skip
    assert leaked_samples([worded]) == [(worded.sample_id, "toilet")]


def test_a_base_whose_tokenizer_splits_the_actions_gets_them_added(root, tmp_path):
    from clcot_kit.core.actions import ACTION_NAMES
    from clcot_kit.training.model import load_vlm
    from clcot_kit.training.tokenizer import SPECIAL_TOKENS

    _, tok = load_vlm(root / "base")
    words = [w for w in tok.get_vocab() if w not in ACTION_NAMES and w not in SPECIAL_TOKENS]
    plain = build_tokenizer([*SPECIAL_TOKENS, *sorted(words)])  # like a BPE: no action tokens
    base = tmp_path / "plain_base"
    build_vlm(PRESET.vlm, plain).save_pretrained(base)
    plain.save_pretrained(base)
    preset = replace(PRESET, finetune=replace(PRESET.finetune, base_model=str(base)))
    run = SimpleNamespace(staging=tmp_path / "adapter", resumed=False)
    run.staging.mkdir()
    stages._finetune(preset, root, run)
    model, tok2, _ = stages.load_finetuned(run.staging)
    ids = action_token_ids(tok2)
    assert len(tok2) == len(plain) + 6 and ids == list(range(len(plain), len(plain) + 6))
    deltas = [p for n, p in model.named_parameters() if "trainable_tokens_delta" in n]
    assert deltas and all(d.shape[0] == 6 and d.abs().sum() > 0 for d in deltas)  # trained
    again, _, _ = stages.load_finetuned(run.staging)
    ids_t = torch.tensor([ids])
    with torch.no_grad():
        assert torch.equal(model(input_ids=ids_t).logits, again(input_ids=ids_t).logits)


def test_sample_chains_write_the_history_as_the_policy_was_trained_to_read_it(root):
    """notebook 05's chains before and after: a policy trained with the blocked mark is shown
    the demonstrator's history with its blocked steps marked, one trained without it is not."""
    from clcot_kit.training.chat import BLOCKED
    from clcot_kit.training.closed_loop import sample_chains
    from clcot_kit.training.examples import previous_actions

    class Recorder:
        def __init__(self, blocked_step):
            self.blocked_step = blocked_step

        def act(self, frames, targets, histories):
            self.histories = histories
            return []

    samples = load_dataset(root / "qa", "hcot", "hd70k")
    samples = [s for s in samples if int(s.provenance["step"]) > 3][:6]
    clean = sorted((root / "demos" / "clean").glob("*.jsonl"))
    plain, marked = Recorder(None), Recorder(10.0)  # 10 m: every forward counts as blocked
    for policy in (plain, marked):
        sample_chains(policy, samples, root / "qa", clean)
        actions = demo_actions(clean, policy.blocked_step)
        assert policy.histories == [previous_actions(s, actions) for s in samples]
    assert not any(BLOCKED in h for h in plain.histories)
    assert any(BLOCKED in h for h in marked.histories)
