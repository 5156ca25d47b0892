"""The training stages' configs (paper §III-D, §IV-B, Table II), one frozen dataclass each.

Kept apart from clcot_kit.core.config (which re-exports them and holds them in `Preset`), as the
annotation configs are. The defaults are the `small` preset's; `tiny` and `paper` override what
differs, each with its reason, in clcot_kit.core.config.
"""

from __future__ import annotations

from dataclasses import dataclass

WEIGHTINGS = ("uniform", "confidence")
"""How stage 1 weights each sample's loss: 1 for all, or the paper's w(c) (§III-D)."""


@dataclass(frozen=True)
class VlmConfig:
    """The compact VLM: an `InternVLForConditionalGeneration` (the paper's family) built from a
    config, a ViT and a Qwen2 decoder joined by InternVL's pixel-shuffle projector."""

    image_size: int = 128
    """Side of the square image the ViT sees: the `small` frame size, so no detail is lost."""
    patch_size: int = 16
    """ViT patch side: 128 / 16 = 8 x 8 = 64 patches, which pixel shuffle (0.5) folds into 16
    image tokens, few enough that a whole chain fits in ~260 tokens."""
    vision_hidden: int = 128
    """ViT width. With 2 layers this is the 1.15 M-parameter model of the feasibility run
    (NOTES.md), which trains at ~0.6 s per batch of 16 on one core."""
    vision_layers: int = 2
    """ViT blocks."""
    text_hidden: int = 128
    """Decoder width (tied input and output embeddings)."""
    text_layers: int = 2
    """Decoder blocks: two is the fewest where attention can combine earlier turns."""
    heads: int = 4
    """Attention heads of both towers (head size 32)."""
    max_positions: int = 512
    """Longest conversation in tokens: hcot samples reach ~350 with their image tokens."""
    seed: int = 0
    """Seed of the random initial weights."""


@dataclass(frozen=True)
class PretrainConfig:
    """Stage 0, the stand-in for a VLM's broad pretraining: captions of egocentric frames of the
    training houses and commonsense QA about every category and room type. No navigation."""

    caption_frames: int = 2400
    """Captioned frames (spread over the training houses). A real VLM has seen many images of
    rooms; 2,400 is ~5 passes-worth of the stage's budget of images."""
    qa_repeats: int = 4
    """How often each commonsense question appears: 21 categories x 9 room types is only a few
    hundred facts, which must be learned by heart, as a VLM knows that towels are in bathrooms."""
    knowledge: str = "prior"
    """The knowledge source of the commonsense QA (clcot_kit.hcot.answerers): `prior`, the
    world's own room-object table, stands for what a real VLM knows of real homes; counts from
    a handful of training houses (`cooccurrence`) would teach their accidents."""
    steps: int = 1500
    """Optimizer steps (~12 min at ~0.45 s per step on one core)."""
    batch_size: int = 16
    """Samples per step (NOTES.md measured the model's speed at 16)."""
    learning_rate: float = 1e-3
    """Full-weight AdamW learning rate: a from-scratch 1 M-parameter model wants a large one."""
    warmup_steps: int = 100
    """Linear warm-up before the cosine decay."""
    weight_decay: float = 0.01
    """AdamW weight decay."""
    seed: int = 0
    """Seed of the data order and the caption frames."""


@dataclass(frozen=True)
class FinetuneConfig:
    """Stage 1: LoRA fine-tuning on the H-CoT QA data (Table II; `paper` has its values)."""

    base_model: str | None = None
    """A local folder of a transformers InternVL checkpoint (`save_pretrained` format, with its
    tokenizer and chat template) to fine-tune instead of the kit's own stage-0 model, e.g. an
    InternVL 1-2B "-hf" checkpoint on a GPU machine. None: the stage-0 output."""
    history_actions: int = 4
    """The agent's previous k actions, written as text into the first question. The action label
    is barely learnable from one frame (issue 12 §0: 0.42 against a majority of 0.40) while the
    last 4 actions alone predict it at 0.66 (NOTES.md). 0 is the paper's prompt (an ablation)."""
    history_blocked: bool = False
    """Write a forward step that moved under half a step as "move_forward blocked" in the history
    line (chat.BLOCKED; from the poses in training, from gps at test time). Off by default: the
    paper's prompt has no history at all; issue 12 §0 measured that, without the mark, every
    learned policy walks into the first wall and stays there."""
    lora_r: int = 8
    """LoRA rank (Table II: 8)."""
    lora_alpha: int = 16
    """LoRA scale numerator (Table II: 16): the update is scaled by alpha / r = 2."""
    lora_dropout: float = 0.05
    """Dropout on the LoRA branch (Table II: 0.05)."""
    target_modules: str = (
        r".*language_model.*\.(q_proj|k_proj|v_proj|o_proj|gate_proj|up_proj|down_proj)"
    )
    """A regex of the modules that get adapters: the decoder's projections only. A list of names
    (q_proj, v_proj) would also hit the ViT, whose modules share the names (NOTES.md)."""
    learning_rate: float = 1e-3
    """Table II: 3e-4 for a 2 B model over 3 epochs of 54k samples; the tiny decoder with a rank-8
    adapter learns nothing at that rate within small's few hundred steps, so small uses 1e-3."""
    batch_size: int = 16
    """Samples per micro-batch (Table II: 16)."""
    gradient_accumulation: int = 1
    """Micro-batches per optimizer step (Table II: 4). 1 on small: 4 would leave a quarter of the
    few hundred steps small can afford."""
    weight_decay: float = 0.006
    """Table II: 0.006."""
    warmup_steps: int = 50
    """Table II: 500 of ~2,500 steps (a fifth); small scales it to its budget."""
    epochs: float = 3.0
    """Passes over the data (Table II: 3)."""
    max_steps: int = 600
    """A cap on optimizer steps (-1: none). 600 (~7 min) keeps `make reproduce` on small within
    its budget; the paper preset has no cap."""
    action_loss_weight: float = 1.0
    """Weight of the 6-way action classification over the six action tokens (§III-D), added to
    the token cross-entropy of every answer turn."""
    weighting: str = "confidence"
    """uniform or confidence (w(c) of clcot_kit.hcot.confidence with the preset's alpha, beta)."""
    variant: str = "hcot"
    """The QA variant trained on (a data/prompts file: Table V's rows)."""
    dataset: str = "hd70k"
    """The QA dataset trained on (Table I's training rows)."""
    save_steps: int = 200
    """Trainer checkpoints every this many steps: a killed run resumes from the last one."""
    logging_steps: int = 10
    """Trainer log interval (the loss curves of notebook 05)."""
    seed: int = 0
    """Seed of the data order, the LoRA initialisation and dropout."""


ACTION_READOUTS = ("parse", "classify")
"""PolicyConfig.action_readout's values."""
CACHE_DTYPES = ("bfloat16", "float32")
"""PolicyConfig.cache_dtype's values (torch dtype names)."""


@dataclass(frozen=True)
class PolicyConfig:
    """The multi-turn policy: the fine-tuned model answers the rounds, then the action."""

    batch_size: int = 64
    """Environments stepped together (one batched decode per step). 64: on small the rate levels
    off between 64 and 128 (benchmarks/training_speed.py: ~40 env-steps/s, 16 gives a third)."""
    max_answer_tokens: int = 40
    """Longest answer of one round, tokens; a longer one is cut and counts as unparsed."""
    action_readout: str = "parse"
    """How the action round is read. "parse": the model writes its answer and the policy parses
    it (the paper's: the VLM answers in text); an answer it cannot parse takes the fallback.
    "classify": the argmax over the six action tokens' logits at the answer's first position,
    the 6-way classification stage 1 trains (§III-D); it always gives an action."""
    cache_dtype: str = "float32"
    """How the fast path (training.decoding.CachedRows) stores keys and values: "float32" or
    "bfloat16". Each decode step's attention reads the whole cache (issue 12 §5): bfloat16 halves
    the bytes and attention multiplies bfloat16 inputs, accumulating in float32. On small its
    speed-up ranged 0.70-1.40x, and it changed 16 of 209 decisions (a greedy chain flips on a
    rounding); float32 decides as the model's own forward does (benchmarks/training_speed.py)."""
    workers: int = 2
    """Processes that play closed-loop episodes (training.policy_workers), each with its own copy
    of the policy on one thread and a share of the episodes. On small's model, batch 64, a second
    process gained 1.68-2.11x, a second torch thread 1.55-1.67x (benchmarks/training_speed.py);
    in closed loop, where each worker also steps its own environments, two ran 1.71x as fast."""
    fallback_action: str = "turn_left"
    """Taken when the action answer cannot be parsed: turning is safe (no collision, no wrong
    stop) and shows a new view, so a confused policy keeps searching instead of ending."""
