"""The multi-turn policy: the fine-tuned model answers the rounds itself, turn by turn (§IV-B).

For a batch of observations and targets, `ChainPolicy.act` runs the variant's conversation:

1. one prefill of the first question (the image as `<img>` + N x `<IMG_CONTEXT>` + `</img>`, the
   agent's last k actions, the question) for the whole batch, left-padded;
2. greedy decoding of each answer with the KV cache, until every row has ended its turn
   (the template's end-of-turn token) or reached `max_answer_tokens` (cut: the turn is closed);
3. the next fixed question inserted as **one chunk** per row (the template's tokens between the
   end of an answer and the start of the next), one forward for the batch;
4. after the last round, the action answer is parsed (prompts.parse_action). An answer it cannot
   parse falls back to `PolicyConfig.fallback_action` and is counted. With
   `PolicyConfig.action_readout = "classify"` the action is instead the argmax over the six
   action tokens' logits where the answer starts (the 6-way classification stage 1 trains).

Rows are kept in lockstep: a row that ended its answer early feeds masked padding until the
batch's longest answer ends (the cache never needs rows of different lengths), and positions
are counted per row from its real tokens, so padding changes nothing a row sees
(tests/test_policy.py checks batched answers against one-at-a-time ones). Environments whose
episode ended leave the batch at the next step (`run_batched`).

Speed (issue 12 §5; benchmarks/training_speed.py measures both paths): on an InternVL model
with a Qwen2 decoder the policy runs its own copy of the weights (LoRA merged) through
clcot_kit.training.decoding.CachedRows: a preallocated cache, the decoder written out, rows
whose answer has ended left out of the decode steps, keys and values stored as
`PolicyConfig.cache_dtype` says. Any other model goes through its own forward and transformers'
cache. The prompt pieces are rendered once per target and history. In closed loop,
`run_batched` plays the episodes in `PolicyConfig.workers` processes (training.policy_workers).

It reads only the observation: `rgb` and `objectgoal` (the target's id), and its own past actions.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
import torch
from transformers import PreTrainedTokenizerBase

from clcot_kit.core import layout
from clcot_kit.core.actions import ACTION_NAMES
from clcot_kit.core.config_training import ACTION_READOUTS, CACHE_DTYPES, PolicyConfig
from clcot_kit.hcot import prompts as pr
from clcot_kit.sim.agents import run_lockstep
from clcot_kit.training import decoding
from clcot_kit.training.chat import (
    action_token_ids,
    chat_ids,
    history_codes,
    questions,
    to_messages,
    with_history,
)
from clcot_kit.training.model import image_placeholder, image_size, pixel_values
from clcot_kit.training.tokenizer import IM_END

DUMMY_ANSWER = "none"
"""Stands in for an answer when rendering the template around it (any text: the template is
checked to render turns as prefixes, so the tokens between turns do not depend on it)."""


@dataclass
class Decision:
    """One environment's step: the action and the conversation that led to it."""

    action: int
    conversation: list[dict]
    parsed: bool
    """False when the action answer could not be parsed (the fallback was taken)."""


class ChainPolicy:
    """Batched multi-turn decoding of a variant's chain (see the module docstring).

    `direct`: decode through decoding.CachedRows (None: when `decoding.supports` the model),
    with a copy of the model's weights as they are now (training the model further does not
    change the policy); False: the model as given, through its own forward and cache.
    `blocked_step`: the agent's forward step when its history line marks blocked steps
    (finetune.history_blocked; ChainSlots reads them from gps), else None."""

    def __init__(
        self, model, tokenizer: PreTrainedTokenizerBase, variant: str, history_actions: int,
        cfg: PolicyConfig | None = None, direct: bool | None = None,
        blocked_step: float | None = None,
    ):  # fmt: skip
        if direct is None:
            direct = decoding.supports(model)
        self.direct = direct
        self.model = decoding.inference_copy(model) if direct else model.eval()
        self.decoder = decoding.Decoder(self.model) if direct else None
        self._store: list[torch.Tensor] = []  # the cache's buffers, kept from batch to batch
        self.tok, self.variant = tokenizer, variant
        self.history, self.cfg = history_actions, cfg or PolicyConfig()
        self.blocked_step = blocked_step
        if self.cfg.action_readout not in ACTION_READOUTS:
            raise ValueError(f"policy.action_readout {self.cfg.action_readout!r}: allowed "
                             f"{', '.join(ACTION_READOUTS)}")  # fmt: skip
        if self.cfg.cache_dtype not in CACHE_DTYPES:
            raise ValueError(f"policy.cache_dtype {self.cfg.cache_dtype!r}: allowed "
                             f"{', '.join(CACHE_DTYPES)}")  # fmt: skip
        self.action_ids = (
            action_token_ids(tokenizer) if self.cfg.action_readout == "classify" else []
        )
        config = model.config
        self.placeholder, self.side = image_placeholder(config), image_size(config)
        self.end = tokenizer.convert_tokens_to_ids(IM_END)
        if self.end is None or self.end == tokenizer.unk_token_id:
            self.end = tokenizer.eos_token_id
        self.pad = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else self.end
        self.fallback = ACTION_NAMES.index(self.cfg.fallback_action)
        self.counts: Counter = Counter()
        """steps, unparsed, cut answers, cache slots read (decoding.CachedRows.slots_read):
        what the policy has done so far."""
        self._questions: dict[str, list[str]] = {}
        self._chunks: dict[str, list[list[int]]] = {}
        self._firsts: dict[tuple, tuple[list[int], list[str]]] = {}

    def __reduce__(self):
        """Pickled for a worker process (training.policy_workers) as its weights, tokenizer and
        settings, rebuilt there: transformers models hold hooks that do not pickle."""
        if not self.direct:
            raise TypeError("only a ChainPolicy on the fast path (an InternVL model) can be sent "
                            "to worker processes: play it with workers=1")  # fmt: skip
        m = self.model
        settings = self.variant, self.history, self.cfg, True, self.blocked_step
        return _rebuilt, (type(m), m.config, m.state_dict(), self.tok, settings)

    # ---- the fixed text between answers (rendered once per target and history) -----------------
    def questions(self, target: str) -> list[str]:
        if target not in self._questions:  # load_template reads and checks a TOML file
            self._questions[target] = questions(self.variant, target)
        return self._questions[target]

    def _conversation(self, target: str, previous: list[int], turns: int) -> list[dict]:
        """The first `turns` questions with placeholder answers, the history line written as in
        training (chat.with_history)."""
        conversation = []
        for q in self.questions(target)[:turns]:
            conversation += [{"from": "human", "value": q}, {"from": "gpt", "value": DUMMY_ANSWER}]
        return with_history(conversation, previous, self.history)

    def _first(self, target: str, previous: list[int]) -> tuple[list[int], list[str]]:
        """The first prompt's ids and the questions as the conversation shows them; cached by
        target and the last k actions (all the history line depends on)."""
        key = (target, tuple(previous[-self.history :]) if self.history > 0 else ())
        if key not in self._firsts:
            conversation = self._conversation(target, previous, len(self.questions(target)))
            messages = to_messages(conversation[:1], self.placeholder)
            ids = chat_ids(self.tok, messages, prompt=True)
            self._firsts[key] = ids, [t["value"] for t in conversation[::2]]
        return self._firsts[key]

    def first_prompt(self, target: str, previous: list[int]) -> list[int]:
        return list(self._first(target, previous)[0])

    def chunks(self, target: str) -> list[list[int]]:
        """Per later question j: the tokens after answer j-1's end-of-turn token up to the start
        of answer j (cached per target)."""
        if target not in self._chunks:
            n = len(self.questions(target))
            full = to_messages(self._conversation(target, [], n), self.placeholder)
            out = []
            for j in range(1, n):
                answered = chat_ids(self.tok, full[: 2 * j], prompt=False)
                asked = chat_ids(self.tok, full[: 2 * j + 1], prompt=True)
                tail = answered[len(answered) - answered[::-1].index(self.end) :]
                out.append(tail + asked[len(answered) :])
            self._chunks[target] = out
        return self._chunks[target]

    # ---- decoding ------------------------------------------------------------------------------
    @torch.no_grad()
    def act(
        self, frames: np.ndarray, targets: list[str], histories: list[list[int]]
    ) -> list[Decision]:
        """Actions for a batch: frames (B, H, W, 3) uint8, target names, each row's past actions."""
        prompts = [self._first(t, h)[0] for t, h in zip(targets, histories, strict=True)]
        n_rounds = len(self.questions(targets[0]))
        chunks = [[self.chunks(t)[r] for t in targets] for r in range(n_rounds - 1)]
        state = self._batch(prompts, chunks)
        logits = state.feed(prompts, pixel_values(frames, self.side))
        answers: list[list[list[int]]] = [[] for _ in targets]
        for r in range(n_rounds):
            if r == n_rounds - 1 and self.cfg.action_readout == "classify":
                tokens, cut = classify_action(logits, self.action_ids), np.zeros(len(targets), bool)
            else:
                tokens, cut = self._answer(state, logits)
            self.counts["cut answers"] += int(cut.sum())
            for i, t in enumerate(tokens):
                answers[i].append(t)
            if r + 1 < n_rounds:
                logits = state.feed(chunks[r], closing=cut)
        if isinstance(state, decoding.CachedRows):
            self.counts["cache slots read"] += state.slots_read
        return [self._decision(targets[i], histories[i], answers[i]) for i in range(len(targets))]

    def _batch(self, prompts: list[list[int]], chunks: list[list[list[int]]]) -> decoding.Rows:
        if not self.direct:
            return decoding.Rows(self.model, len(prompts), self.pad, self.end)
        # the longest the lockstep rows can get: the prompt, every answer at the cap, each chunk
        # after a closing end-of-turn token
        longest = max(map(len, prompts)) + (len(chunks) + 1) * self.cfg.max_answer_tokens
        longest += sum(1 + max(map(len, c)) for c in chunks)
        dtype = getattr(torch, self.cfg.cache_dtype)
        return decoding.CachedRows(
            self.model, self.decoder, len(prompts), self.pad, self.end, longest, self._store, dtype
        )

    def _answer(self, state: decoding.Rows, logits: torch.Tensor) -> tuple[list, np.ndarray]:
        """Greedy tokens of one answer per row (without the end token); which rows were cut.
        A row is live until it emits the end token; it has then emitted `lengths` tokens."""
        rows, cap = len(logits), self.cfg.max_answer_tokens
        tokens = torch.zeros((rows, cap), dtype=torch.long)
        lengths = torch.zeros(rows, dtype=torch.long)
        live = torch.ones(rows, dtype=torch.bool)
        for t in range(cap):
            nxt = logits.argmax(dim=-1)
            live &= nxt != self.end
            if not live.any():
                break
            tokens[:, t], lengths = nxt, lengths + live
            logits = state.step(nxt, live)  # also after the last token: a cut answer is cached
        answers = [row[:n].tolist() for row, n in zip(tokens, lengths.tolist(), strict=True)]
        return answers, live.numpy()

    def _decision(self, target: str, previous: list[int], answers: list[list[int]]) -> Decision:
        texts = [self.tok.decode(a, skip_special_tokens=True).strip() for a in answers]
        asked = self._first(target, previous)[1]
        conversation = []
        for question, text in zip(asked, texts, strict=True):
            conversation += [{"from": "human", "value": question}, {"from": "gpt", "value": text}]
        action = pr.parse_action(texts[-1]) if texts else None
        self.counts["steps"] += 1
        if action is None:
            self.counts["unparsed"] += 1
        return Decision(
            self.fallback if action is None else action, conversation, action is not None
        )


def _rebuilt(model_class, config, state: dict, tokenizer, settings: tuple) -> ChainPolicy:
    """A ChainPolicy from what `ChainPolicy.__reduce__` sent (its merged weights)."""
    model = model_class(config)
    model.load_state_dict(state)
    return ChainPolicy(model, tokenizer, *settings)


def classify_action(logits: torch.Tensor, action_ids: list[int]) -> list[list[int]]:
    """Per row of `logits` (B, V), the action token with the highest logit: a one-token answer."""
    choice = logits[:, action_ids].argmax(dim=-1)  # (B,)
    return [[action_ids[c]] for c in choice.tolist()]


def target_name(obs: dict) -> str:
    return layout.CATEGORIES[int(obs["objectgoal"][0])].name


class ChainSlots:
    """A ChainPolicy behind `sim.agents.run_lockstep`'s slot interface: each slot's past actions
    (its history line, a blocked forward step marked from gps when the policy has a
    `blocked_step`) and the decisions of the first `keep_chains` episodes."""

    def __init__(self, policy: ChainPolicy, keep_chains: int = 1):
        self.policy, self.keep = policy, keep_chains
        self.chains: dict[int, list[Decision]] = {}  # episode index -> its decisions

    def start(self, n: int) -> None:
        self.actions: list[list[int]] = [[] for _ in range(n)]
        self.gps: list[np.ndarray | None] = [None] * n
        self.index = [-1] * n

    def reset_slot(self, slot: int, index: int) -> None:
        self.actions[slot], self.gps[slot], self.index[slot] = [], None, index
        if index < self.keep:
            self.chains[index] = []

    def act_slots(self, observations: list[dict], slots: list[int]) -> list[int]:
        frames = np.stack([o["rgb"] for o in observations])
        targets = [target_name(o) for o in observations]
        if self.policy.blocked_step is not None:
            for slot, obs in zip(slots, observations, strict=True):
                self._mark_blocked(slot, obs["gps"])
        decisions = self.policy.act(frames, targets, [self.actions[s] for s in slots])
        for slot, decision in zip(slots, decisions, strict=True):
            self.actions[slot].append(decision.action)
            if self.index[slot] in self.chains:
                self.chains[self.index[slot]].append(decision)
        return [d.action for d in decisions]

    def _mark_blocked(self, slot: int, gps: np.ndarray) -> None:
        """The slot's last action as chat.BLOCKED when it was a forward step that came short."""
        previous, self.gps[slot] = self.gps[slot], np.asarray(gps, float).copy()
        if previous is not None and self.actions[slot]:
            codes = history_codes(
                self.actions[slot][-1:], [previous, gps], self.policy.blocked_step
            )
            self.actions[slot][-1] = codes[0]


def run_batched(
    make_env, policy: ChainPolicy, episodes: list, batch_size: int, keep_chains: int = 1,
    progress: bool = True, workers: int | None = None,
) -> tuple[list, list[list[Decision]]]:  # fmt: skip
    """Play `episodes` with up to `batch_size` environments stepped together (`make_env()` makes
    one; `sim.agents.run_lockstep`); a finished episode's environment takes the next episode.
    Returns the trajectories in episode order and the decisions of the first `keep_chains`
    episodes. `workers` processes (None: `policy.cfg.workers`) play interleaved shares, each
    with `batch_size` environments (training.policy_workers); `make_env` must then pickle
    (a functools.partial of ObjectNavEnv, not a lambda), and a script needs the
    `if __name__ == "__main__":` guard (the workers are spawned: they import the script)."""
    if workers is None:
        workers = policy.cfg.workers if isinstance(policy, ChainPolicy) else 1
    if workers > 1 and len(episodes) > 1:
        from clcot_kit.training import policy_workers

        workers = min(workers, len(episodes))
        return policy_workers.play(
            make_env, policy, ChainSlots, episodes, batch_size, keep_chains, progress, workers
        )
    slots = ChainSlots(policy, keep_chains)
    trajectories = run_lockstep(make_env, slots, episodes, batch_size, progress, desc="policy")
    return trajectories, [slots.chains[i] for i in range(min(keep_chains, len(episodes)))]
