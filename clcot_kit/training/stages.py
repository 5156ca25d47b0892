"""The training stages behind `python -m clcot_kit pretrain` and `finetune`.

- **pretrain** (stage 0) -> runs/<preset>/models/base/: the kit's tokenizer (its vocabulary is
  every word of stage 0's corpus and of the QA variants), a VLM of `VlmConfig`'s size trained
  full-weight on clcot_kit.training.pretrain_data, saved with `save_pretrained` (safetensors).
- **finetune** (stage 1) -> runs/<preset>/models/<variant>-<dataset>-<weighting>-h<k>/: a peft
  LoRA adapter (adapter_model.safetensors) on the stage-0 model, or on `finetune.base_model`,
  trained by ConfidenceWeightedTrainer on one QA dataset; `training.json` says what it was made
  from, so `load_finetuned` rebuilds it.

Both are stages of clcot_kit.core.stage (manifest, lock, staging folder swapped in whole) and
resumable: a killed run keeps its staging folder and Trainer's checkpoints, and the next run with
the same inputs continues from the last checkpoint. Each writes `log.json` (Trainer's log history
without timings: same preset and seed, same bytes) and `summary.json`.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, replace
from functools import partial
from pathlib import Path

import torch
from peft import LoraConfig, PeftModel, get_peft_model
from transformers import AutoTokenizer

from clcot_kit.core.config import Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.manifest import file_sha256, manifest_hash
from clcot_kit.core.stage import STAGES, StageRun, check_current, run_stage, spec_folder
from clcot_kit.hcot.answerers import make_knowledge
from clcot_kit.hcot.datasets import check_training_dataset
from clcot_kit.hcot.prompts import check_variant, variant_names
from clcot_kit.hcot.qa import load_dataset, load_samples
from clcot_kit.training import pretrain_data as p0
from clcot_kit.training.chat import (
    BLOCKED,
    HISTORY_NAMES,
    action_token_ids,
    ensure_action_tokens,
    history_text,
)
from clcot_kit.training.examples import demo_actions, example, qa_examples
from clcot_kit.training.leakage import check_stage1_targets
from clcot_kit.training.model import build_vlm, count_parameters, image_placeholder, load_vlm
from clcot_kit.training.run import RunSettings, drop_checkpoints, train
from clcot_kit.training.tokenizer import build_tokenizer, build_vocabulary, unknown_words

TRAINING_FILE = "training.json"


# ---- stage 0 ------------------------------------------------------------------------------------
def pretrain(preset: Preset, out: Path, force: bool = False) -> dict:
    """Stage 0 into runs/<preset>/models/base (see the module docstring)."""
    return run_stage("pretrain", preset, out, partial(_pretrain, preset, Path(out)), force=force)


def _pretrain(preset: Preset, out: Path, stage: StageRun) -> dict:
    cfg = preset.pretrain
    frames = p0.caption_frames(preset, cfg.caption_frames, cfg.seed)
    captions = [p0.caption_conversation(p0.frame_detections(frames, i)) for i in range(len(frames))]
    facts = p0.commonsense_conversations(make_knowledge(cfg.knowledge, preset, out / "knowledge"))
    tokenizer = build_tokenizer(build_vocabulary(_corpus_texts(captions + facts, out / "qa")))
    model = build_vlm(preset.vlm, tokenizer)
    placeholder = image_placeholder(model.config)
    seen = [example(tokenizer, c, placeholder, frames.rgb[i], has_action=False)
            for i, c in enumerate(captions)]  # fmt: skip
    known = [example(tokenizer, c, placeholder, None, has_action=False) for c in facts]
    examples = seen + known * cfg.qa_repeats
    settings = RunSettings(cfg.steps, cfg.batch_size, cfg.learning_rate, cfg.warmup_steps,
                           cfg.weight_decay, cfg.seed,
                           save_steps=max(1, cfg.steps // 4))  # fmt: skip
    result = train(model, examples, settings, stage.staging, tokenizer.pad_token_id,
                   resume=stage.resumed)  # fmt: skip
    model.save_pretrained(stage.staging)
    tokenizer.save_pretrained(stage.staging)
    drop_checkpoints(stage.staging)
    corpus = {"captions": captions[:20], "commonsense": facts[:20]}
    summary = {"parameters": count_parameters(model), "vocabulary": len(tokenizer),
               "captions": len(captions), "commonsense": len(facts), "examples": len(examples),
               "steps": result["steps"], "final_loss": _final_loss(result["log"])}  # fmt: skip
    _write_json(stage.staging / "corpus_sample.json", corpus)
    _write_json(stage.staging / "log.json", result["log"])
    _write_json(stage.staging / "summary.json", summary)
    return {**summary, **result["timing"]}


def _corpus_texts(conversations: list[list[dict]], qa_root: Path) -> list[str]:
    """Every text the model will read: stage 0's, every QA variant's, the history lines."""
    texts = [t["value"] for c in conversations for t in c]
    for variant in variant_names():
        path = qa_root / variant / "samples.jsonl"
        if path.exists():
            texts += [t["value"] for s in load_samples(path) for t in s.conversation]
    texts += [history_text(range(len(HISTORY_NAMES)), k) for k in range(1, 10)]
    return texts


# ---- stage 1 ------------------------------------------------------------------------------------
def finetune(
    preset: Preset, out: Path, variant: str | None = None, dataset: str | None = None,
    weighting: str | None = None, history: int | None = None, force: bool = False,
    blocked: bool | None = None,
) -> dict:  # fmt: skip
    """Stage 1: LoRA on one QA dataset (defaults: the preset's finetune config; `history` is
    finetune.history_actions, 0 for the paper's prompt; `blocked` finetune.history_blocked)."""
    overrides = {"variant": variant, "dataset": dataset, "weighting": weighting,
                 "history_actions": history, "history_blocked": blocked}  # fmt: skip
    cfg = replace(preset.finetune, **{k: v for k, v in overrides.items() if v is not None})
    check_variant(cfg.variant)
    check_training_dataset(cfg.dataset, "finetune --dataset")
    if not 0 <= cfg.history_actions <= 16:
        raise ValueError(f"finetune --history {cfg.history_actions}: allowed 0..16 actions")
    preset, out = replace(preset, finetune=cfg), Path(out)
    params = {**finetune_params(cfg), "base": base_fingerprint(preset, out)}
    if _rank() > 0:  # under torchrun: rank 0 runs the stage, the others only train beside it
        return _finetune_worker(preset, out, params)
    build = partial(_finetune, preset, out)
    return run_stage("finetune", preset, out, build, params=params, force=force)


def _rank() -> int:
    return int(os.environ.get("RANK", "0"))


def _finetune_worker(preset: Preset, out: Path, params: dict) -> dict:
    """A non-zero rank of a distributed run: the same examples and model, the same `train`
    (Trainer keeps the ranks in step and saves only on rank 0); no lock, no files written."""
    folder = spec_folder(STAGES["finetune"], out, params)
    staging = folder.with_name(folder.name + ".staging")
    model, tokenizer, examples, _, _ = _prepare(preset, out)
    resume = (staging / "checkpoints").is_dir()
    result = train_adapter(preset, model, tokenizer, examples, staging, resume)
    return {"rank": _rank(), "steps": result["steps"]}


def _prepare(preset: Preset, out: Path):
    """The base model with its adapter, its tokenizer, the examples, the action tokens added,
    and the samples of the preset's finetune config."""
    cfg = preset.finetune
    samples = load_dataset(out / "qa", cfg.variant, cfg.dataset)
    check_stage1_targets(samples, cfg.dataset)
    clean = sorted((out / "demos" / "clean").glob("*.jsonl"))
    actions = demo_actions(clean, blocked_step(preset))
    return (*adapter_inputs(preset, out, samples, out / "qa", actions), samples)


def check_history_words(tokenizer, base: Path) -> None:
    """Refuse a base whose tokenizer lacks a word of the history line (a base built before
    finetune.history_blocked existed reads "blocked" as <unk>)."""
    missing = unknown_words(tokenizer, [history_text([BLOCKED], 1)])
    if missing:
        raise ValueError(f"{base}: its tokenizer has no token for {', '.join(missing)!s}, which "
                         "finetune.history_blocked writes; rebuild stage 0: python -m clcot_kit "
                         "pretrain --force")  # fmt: skip


def blocked_step(preset: Preset, history_blocked: bool | None = None) -> float | None:
    """The forward step when the history marks blocked steps, else None: `history_blocked` as
    a model was trained (its saved finetune config), or by default the preset's."""
    marked = preset.finetune.history_blocked if history_blocked is None else history_blocked
    return preset.agent.forward_step if marked else None


def adapter_inputs(
    preset: Preset, out: Path, samples: list, qa_root: Path, actions: dict[str, list[int]]
) -> tuple:
    """(base model with a fresh adapter, tokenizer, examples, action tokens added) for stage 1
    on `samples` (frames under `qa_root`, `actions`: demo id -> its actions, the history)."""
    cfg = preset.finetune
    model, tokenizer = load_vlm(base_folder(preset, out))
    if cfg.history_blocked:
        check_history_words(tokenizer, base_folder(preset, out))
    added = ensure_action_tokens(model, tokenizer)
    examples = qa_examples(samples, qa_root, tokenizer, image_placeholder(model.config),
                           cfg.history_actions, actions, progress=_rank() == 0)  # fmt: skip
    return add_lora(model, cfg, added), tokenizer, examples, added


def train_adapter(preset: Preset, model, tokenizer, examples, folder: Path, resume: bool) -> dict:
    """Stage 1's training run of `model` (with its adapter) on `examples`, into `folder`
    (Trainer's checkpoints there; `resume` continues from the last)."""
    cfg, c = preset.finetune, preset.confidence
    settings = RunSettings(cfg.max_steps, cfg.batch_size, cfg.learning_rate, cfg.warmup_steps,
                           cfg.weight_decay, cfg.seed, cfg.epochs, cfg.gradient_accumulation,
                           cfg.save_steps, cfg.logging_steps)  # fmt: skip
    return train(model, examples, settings, folder, tokenizer.pad_token_id, resume=resume,
                 action_ids=action_token_ids(tokenizer),
                 action_loss_weight=cfg.action_loss_weight, weighting=cfg.weighting,
                 alpha=c.alpha, beta=c.beta)  # fmt: skip


def finetune_params(cfg) -> dict:
    """The folder fields of a stage-1 output: models/<variant>-<dataset>-<weighting>-h<k>."""
    return {"variant": cfg.variant, "dataset": cfg.dataset, "weighting": cfg.weighting,
            "history": history_field(cfg)}  # fmt: skip


def history_field(cfg) -> int | str:
    """The folder's history field: k, or "<k>b" when the history marks blocked steps."""
    return f"{cfg.history_actions}b" if cfg.history_blocked else cfg.history_actions


def finetuned_folder(preset: Preset, out: Path, **overrides) -> Path:
    """The stage-1 folder of the preset's finetune config, with `overrides` of its fields
    (`weighting="uniform"`, `history_actions=0`)."""
    cfg = replace(preset.finetune, **overrides)
    return spec_folder(STAGES["finetune"], Path(out), finetune_params(cfg))


def base_fingerprint(preset: Preset, out: Path) -> dict:
    """What the adapter is trained on: the stage-0 manifest, or the local checkpoint's config."""
    base = preset.finetune.base_model
    if base is None:
        check_current("pretrain", preset, out, downstream="finetune")
        return {"pretrain": manifest_hash(spec_folder(STAGES["pretrain"], out))}
    config = Path(base) / "config.json"
    if not config.is_file():
        raise ValueError(f"finetune.base_model = {base!r}: not a model folder (no config.json)")
    return {"path": str(Path(base).resolve()), "config_sha256": file_sha256(config)}


def base_folder(preset: Preset, out: Path) -> Path:
    base = preset.finetune.base_model
    return Path(base) if base is not None else spec_folder(STAGES["pretrain"], Path(out))


def _finetune(preset: Preset, out: Path, stage: StageRun) -> dict:
    model, tokenizer, examples, added, samples = _prepare(preset, out)
    result = train_adapter(preset, model, tokenizer, examples, stage.staging, stage.resumed)
    return save_adapter(preset, out, stage.staging, model, tokenizer, added, result, len(samples))


def save_adapter(
    preset: Preset, out: Path, folder: Path, model, tokenizer, added: list[int], result: dict,
    samples: int,
) -> dict:  # fmt: skip
    """A stage-1 folder's files (what `load_finetuned` reads): the adapter in peft's format, the
    tokenizer when action tokens were added, training.json, log.json, summary.json. Returns the
    summary with the run's timing."""
    # peft records the base's path; relative to the run folder, so the bytes do not depend on it
    model.peft_config["default"].base_model_name_or_path = _base_record(preset, out)
    # peft's format: adapter_model.safetensors + config; the embedding matrix only when action
    # tokens were added (its new rows are part of the model then)
    model.save_pretrained(folder, save_embedding_layers=bool(added))
    # peft's model card names the base by its absolute path: the run's bytes would depend on
    # where it ran; training.json says the same relative to the run folder
    (folder / "README.md").unlink(missing_ok=True)
    if added:  # the tokenizer with the action tokens travels with the adapter
        tokenizer.save_pretrained(folder)
    drop_checkpoints(folder)
    base_config = base_folder(preset, out) / "config.json"
    record = {"base": _base_record(preset, out), "finetune": asdict(preset.finetune),
              "base_config_sha256": file_sha256(base_config)}  # fmt: skip
    summary = {"samples": samples, "trainable": count_parameters(model, trainable_only=True),
               "parameters": count_parameters(model), "steps": result["steps"],
               "final_loss": _final_loss(result["log"])}  # fmt: skip
    _write_json(folder / TRAINING_FILE, record)
    _write_json(folder / "log.json", result["log"])
    _write_json(folder / "summary.json", summary)
    return {**summary, **result["timing"]}


def _base_record(preset: Preset, out: Path) -> str:
    """The base model's folder, relative to the run folder when it is the stage-0 output."""
    base = base_folder(preset, out)
    return "models/base" if preset.finetune.base_model is None else str(base.resolve())


def add_lora(model, cfg, new_tokens: list[int] | None = None) -> PeftModel:
    """peft LoRA adapters on the decoder's projections (FinetuneConfig's fields), and trainable
    embedding rows for `new_tokens` (the action tokens ensure_action_tokens added)."""
    tokens = {"embed_tokens": list(new_tokens)} if new_tokens else None
    # LoRA's A matrices start random: seed here, or they would depend on what this process ran
    # before (reproduce trains stage 0 first; a rerun of stage 1 alone does not)
    torch.manual_seed(cfg.seed)
    lora = LoraConfig(r=cfg.lora_r, lora_alpha=cfg.lora_alpha, lora_dropout=cfg.lora_dropout,
                      target_modules=cfg.target_modules,
                      trainable_token_indices=tokens)  # fmt: skip
    peft_model = get_peft_model(model, lora)
    if not any(p.requires_grad for p in peft_model.parameters()):
        raise ValueError(f"finetune.target_modules {cfg.target_modules!r} matches no module")
    return peft_model


def load_finetuned(folder: str | Path, run: str | Path | None = None):
    """(model with its adapter, tokenizer, FinetuneConfig fields) of a stage-1 folder."""
    folder = Path(folder)
    record_file = folder / TRAINING_FILE
    if not record_file.is_file():
        raise ValueError(f"{folder}: not a fine-tuned model folder (no {TRAINING_FILE}); run "
                         "`python -m clcot_kit finetune` first")  # fmt: skip
    record = json.loads(record_file.read_text())
    base = Path(record["base"])
    base = base if base.is_absolute() else Path(run or folder.parent.parent) / base
    if not (base / "config.json").is_file():
        raise ValueError(f"{folder}: its base model {base} is missing (no config.json)")
    if file_sha256(base / "config.json") != record.get("base_config_sha256"):
        raise ValueError(f"{folder}: its adapter was trained on another base model than the one "
                         f"now in {base} (config.json differs); fine-tune it again")  # fmt: skip
    model, tokenizer = load_vlm(base)
    if (folder / "tokenizer.json").is_file():  # action tokens were added in stage 1
        tokenizer = AutoTokenizer.from_pretrained(folder, local_files_only=True)
        model.resize_token_embeddings(len(tokenizer))
    return PeftModel.from_pretrained(model, folder).eval(), tokenizer, record["finetune"]


def _final_loss(log: list[dict]) -> float | None:
    losses = [row["loss"] for row in log if "loss" in row]
    return round(losses[-1], 4) if losses else None


def _write_json(path: Path, data) -> None:
    write_atomic(path, json.dumps(data, indent=1, sort_keys=True, default=str) + "\n")
