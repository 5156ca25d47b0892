"""The multi-turn policy: the fine-tuned model answers the rounds itself, turn by turn (§IV-B).

For a batch of observations and targets, `ChainPolicy.act` runs the variant's conversation:

1. one prefill of the first question (the image as `<img>` + N x `<IMG_CONTEXT>` + `</img>`, the
   agent's last k actions, the question) for the whole batch, left-padded;
2. greedy decoding of each answer with the KV cache, until every row has ended its turn
   (the template's end-of-turn token) or reached `max_answer_tokens` (cut: the turn is closed);
3. the next fixed question inserted as **one chunk** per row (the template's tokens between the
   end of an answer and the start of the next), one forward for the batch;
4. after the last round, the action answer is parsed (prompts.parse_action). An answer it cannot
   parse falls back to `PolicyConfig.fallback_action` and is counted.

Rows are kept in lockstep: a row that ended its answer early feeds masked padding until the
batch's longest answer ends (the cache never needs rows of different lengths), and positions
are counted per row from its real tokens, so padding changes nothing a row sees
(tests/test_policy.py checks batched answers against one-at-a-time ones). Environments whose
episode ended leave the batch at the next step (`run_batched`).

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
from clcot_kit.core.config_training import PolicyConfig
from clcot_kit.hcot import prompts as pr
from clcot_kit.training.chat import chat_ids, questions, to_messages, with_history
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
    """Batched multi-turn decoding of a variant's chain (see the module docstring)."""

    def __init__(
        self, model, tokenizer: PreTrainedTokenizerBase, variant: str, history_actions: int,
        cfg: PolicyConfig | None = None,
    ):  # fmt: skip
        self.model, self.tok, self.variant = model.eval(), tokenizer, variant
        self.history, self.cfg = history_actions, cfg or PolicyConfig()
        config = model.config
        self.placeholder, self.side = image_placeholder(config), image_size(config)
        self.end = tokenizer.convert_tokens_to_ids(IM_END)
        if self.end is None or self.end == tokenizer.unk_token_id:
            self.end = tokenizer.eos_token_id
        self.pad = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else self.end
        self.fallback = ACTION_NAMES.index(self.cfg.fallback_action)
        self.counts: Counter = Counter()
        """steps, unparsed, cut answers: what the policy has done so far."""
        self._chunks: dict[str, list[list[int]]] = {}

    # ---- the fixed text between answers --------------------------------------------------------
    def _messages(self, target: str, previous: list[int], turns: int) -> list[dict]:
        """The first `turns` questions with placeholder answers, the history line written as in
        training (chat.with_history)."""
        qs = questions(self.variant, target)[:turns]
        conversation = []
        for q in qs:
            conversation += [{"from": "human", "value": q}, {"from": "gpt", "value": DUMMY_ANSWER}]
        conversation = with_history(conversation, previous, self.history)
        return to_messages(conversation, self.placeholder)

    def _ids(self, messages: list[dict], prompt: bool) -> list[int]:
        return chat_ids(self.tok, messages, prompt)

    def first_prompt(self, target: str, previous: list[int]) -> list[int]:
        return self._ids(self._messages(target, previous, 1)[:1], prompt=True)

    def chunks(self, target: str) -> list[list[int]]:
        """Per later question j: the tokens after answer j-1's end-of-turn token up to the start
        of answer j (cached per target)."""
        if target not in self._chunks:
            n = len(questions(self.variant, target))
            full = self._messages(target, [], n)
            out = []
            for j in range(1, n):
                answered = self._ids(full[: 2 * j], prompt=False)
                asked = self._ids(full[: 2 * j + 1], prompt=True)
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
        state = _Batch(self, len(targets))
        prompts = [self.first_prompt(t, h) for t, h in zip(targets, histories, strict=True)]
        logits = state.feed(prompts, pixel_values(frames, self.side))
        answers: list[list[list[int]]] = [[] for _ in targets]
        n_rounds = len(questions(self.variant, targets[0]))
        for r in range(n_rounds):
            tokens, cut = self._answer(state, logits)
            self.counts["cut answers"] += int(cut.sum())
            for i, t in enumerate(tokens):
                answers[i].append(t)
            if r + 1 < n_rounds:
                logits = state.feed([self.chunks(t)[r] for t in targets], closing=cut)
        return [self._decision(targets[i], histories[i], answers[i]) for i in range(len(targets))]

    def _answer(self, state: _Batch, logits: torch.Tensor) -> tuple[list[list[int]], np.ndarray]:
        """Greedy tokens of one answer per row (without the end token); which rows were cut."""
        B = len(logits)
        tokens: list[list[int]] = [[] for _ in range(B)]
        done = np.zeros(B, bool)
        for _ in range(self.cfg.max_answer_tokens):
            nxt = logits.argmax(dim=-1).tolist()
            for i in np.flatnonzero(~done):
                if nxt[i] == self.end:
                    done[i] = True
                else:
                    tokens[i].append(nxt[i])
            if done.all():
                return tokens, ~done
            step = [[t] if not d else [] for t, d in zip(nxt, done, strict=True)]
            logits = state.feed(step)
        return tokens, ~done

    def _decision(self, target: str, previous: list[int], answers: list[list[int]]) -> Decision:
        texts = [self.tok.decode(a, skip_special_tokens=True).strip() for a in answers]
        qs = self._messages(target, previous, len(texts))
        conversation = []
        for j, text in enumerate(texts):
            question = qs[2 * j]["content"].replace(self.placeholder, "<image>")
            conversation += [{"from": "human", "value": question}, {"from": "gpt", "value": text}]
        action = pr.parse_action(texts[-1]) if texts else None
        self.counts["steps"] += 1
        if action is None:
            self.counts["unparsed"] += 1
        return Decision(
            self.fallback if action is None else action, conversation, action is not None
        )


class _Batch:
    """The KV cache of a batch of rows, fed in lockstep with per-row masks and positions."""

    def __init__(self, policy: ChainPolicy, rows: int):
        self.policy, self.cache = policy, None
        self.mask = torch.zeros((rows, 0), dtype=torch.long)  # (B, T) real token = 1
        self.pos = torch.zeros(rows, dtype=torch.long)  # real tokens so far, per row

    def feed(self, chunks: list[list[int]], pixels=None, closing=None) -> torch.Tensor:
        """Append each row's tokens (left-padded to one length); the next-token logits (B, V).
        `closing` rows get the end-of-turn token first (their answer was cut)."""
        if closing is not None:
            chunks = [
                ([self.policy.end] if c else []) + k for k, c in zip(chunks, closing, strict=True)
            ]
        width = max(1, max(len(c) for c in chunks))
        ids = torch.full((len(chunks), width), self.policy.pad, dtype=torch.long)
        new = torch.zeros((len(chunks), width), dtype=torch.long)
        for i, c in enumerate(chunks):
            if c:
                ids[i, width - len(c) :] = torch.tensor(c)
                new[i, width - len(c) :] = 1
        positions = (self.pos[:, None] + new.cumsum(dim=1) - 1).clamp(min=0)
        self.mask = torch.cat([self.mask, new], dim=1)
        out = self.policy.model(input_ids=ids, attention_mask=self.mask, position_ids=positions,
                                pixel_values=pixels, cache=self.cache, use_cache=True,
                                logits_to_keep=1)  # fmt: skip
        cache = getattr(out, "cache", None)  # transformers 5 names it cache; 4.x past_key_values
        self.cache = cache if cache is not None else getattr(out, "past_key_values", None)
        self.pos += new.sum(dim=1)
        return out.logits[:, -1]


def target_name(obs: dict) -> str:
    return layout.CATEGORIES[int(obs["objectgoal"][0])].name


@dataclass
class _Slot:
    """One environment of a batched run and the episode it is playing."""

    env: object
    episode: object = None
    obs: dict | None = None
    actions: list | None = None
    chains: list | None = None


def run_batched(
    make_env, policy: ChainPolicy, episodes: list, batch_size: int, keep_chains: int = 1,
    progress: bool = True,
) -> tuple[list, list[list[Decision]]]:  # fmt: skip
    """Play `episodes` with up to `batch_size` environments stepped together (`make_env()` makes
    one); a finished episode's environment takes the next episode. Returns the trajectories in
    episode order and the decisions of the first `keep_chains` episodes."""
    from tqdm.auto import tqdm

    queue = list(enumerate(episodes))
    slots = [_Slot(make_env()) for _ in range(min(batch_size, len(episodes)))]
    results: dict[int, object] = {}
    chains: dict[int, list[Decision]] = {}
    bar = tqdm(total=len(episodes), desc="policy", disable=not progress)
    for slot in slots:
        _start(slot, queue)
    while any(s.episode is not None for s in slots):
        live = [s for s in slots if s.episode is not None]
        frames = np.stack([s.obs["rgb"] for s in live])
        decisions = policy.act(frames, [target_name(s.obs) for s in live],
                               [s.actions for s in live])  # fmt: skip
        for slot, d in zip(live, decisions, strict=True):
            if slot.episode[0] < keep_chains:
                slot.chains.append(d)
            slot.obs, _, terminated, truncated, _ = slot.env.step(d.action)
            slot.actions.append(d.action)
            if terminated or truncated:
                index = slot.episode[0]
                results[index] = slot.env.unwrapped.trajectory
                chains[index] = slot.chains
                bar.update(1)
                _start(slot, queue)
    bar.close()
    return [results[i] for i in range(len(episodes))], [
        chains[i] for i in range(keep_chains) if i in chains
    ]


def _start(slot: _Slot, queue: list) -> None:
    if not queue:
        slot.episode = None
        return
    slot.episode = queue.pop(0)
    slot.obs, _ = slot.env.reset(options={"episode": slot.episode[1]})
    slot.actions, slot.chains = [], []
