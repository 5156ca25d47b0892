"""Conversations as the model reads them: chat template, image placeholder, history, labels.

One code path serves the kit's model and a real checkpoint: every conversation goes through the
tokenizer's own `apply_chat_template` (the kit's is ChatML, clcot_kit.training.tokenizer). The
answer spans are found by rendering prefixes: the tokens of turns 1..j with a generation prompt
end where answer j starts, the tokens of turns 1..j (answer included) where it ends. A template
whose prefixes are not prefixes of the whole is refused by name.

The previous k actions (`VlmConfig.history_actions`) are written into the first question, after
the image line: "Your last 4 actions: none, none, turn_left, move_forward." ("none" before the
episode's first step), as the policy writes its own at test time. With
`FinetuneConfig.history_blocked`, a forward step that came up short is written "move_forward
blocked" (`BLOCKED`, read from the poses in training and from `gps` at test time).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from transformers import PreTrainedTokenizerBase

from clcot_kit.core.actions import ACTION_NAMES, MOVE_FORWARD
from clcot_kit.hcot import prompts as pr

IMAGE = "<image>"
IGNORE = -100
"""Label of tokens that are not supervised (questions, image, template)."""
ROLE = {"human": "user", "gpt": "assistant"}
BLOCKED = len(ACTION_NAMES)
"""A history code beside the six actions: a move_forward that moved the agent less than half a
step. Why: a policy that walks into a wall sees "move_forward" in its history either way, and no
demonstrator walks into walls, so without the mark a blocked state looks like a free run."""
HISTORY_NAMES = (*ACTION_NAMES, "move_forward blocked")


@dataclass
class Encoded:
    """One conversation as token ids, with its supervised spans."""

    input_ids: list[int]
    labels: list[int]
    """input_ids on answer tokens, IGNORE elsewhere (the model shifts them itself)."""
    action_position: int
    """Index of the first token of the last answer (the action), or -1 when the conversation
    has no action answer (stage 0)."""
    n_images: int


def history_codes(
    actions: Sequence[int], positions: Sequence[Sequence[float]], forward_step: float
) -> list[int]:
    """`actions` with each move_forward that moved under half of `forward_step` as BLOCKED;
    `positions[i]` is the (x, y) (or gps) before action i (len(actions) or len(actions) + 1)."""
    codes = list(actions)
    for i, a in enumerate(actions[: len(positions) - 1]):
        if a == MOVE_FORWARD and math.dist(positions[i][:2], positions[i + 1][:2]) < (
            0.5 * forward_step
        ):
            codes[i] = BLOCKED
    return codes


def history_text(previous: Sequence[int], k: int) -> str:
    """'Your last k actions: ...' with the k most recent of `previous` (oldest first; codes of
    HISTORY_NAMES)."""
    if k <= 0:
        return ""
    recent = [HISTORY_NAMES[a] for a in list(previous)[-k:]]
    recent = ["none"] * (k - len(recent)) + recent
    return f"Your last {k} actions: {', '.join(recent)}."


def with_history(conversation: list[dict], previous: Sequence[int], k: int) -> list[dict]:
    """The conversation with the history line after the first question's image line."""
    text = history_text(previous, k)
    if not text:
        return conversation
    first = dict(conversation[0])
    head, sep, rest = first["value"].partition("\n")
    first["value"] = f"{head}{sep}{text} {rest}" if head == IMAGE else f"{text} {first['value']}"
    return [first, *conversation[1:]]


def to_messages(conversation: list[dict], placeholder: str) -> list[dict]:
    """Kit turns ({"from", "value"}) as chat messages, each <image> replaced by `placeholder`."""
    messages = []
    for i, turn in enumerate(conversation):
        if turn.get("from") not in ROLE:
            raise ValueError(f"turn {i}: 'from' is {turn.get('from')!r}; allowed: human, gpt")
        messages.append(
            {"role": ROLE[turn["from"]], "content": turn["value"].replace(IMAGE, placeholder)}
        )
    return messages


def chat_ids(tokenizer: PreTrainedTokenizerBase, messages: list[dict], prompt: bool) -> list[int]:
    """The token ids of chat messages through the tokenizer's own template (the policy's prompts
    and chunks)."""
    ids = tokenizer.apply_chat_template(
        messages, tokenize=True, add_generation_prompt=prompt, return_dict=False
    )
    return list(ids)


def _text(tokenizer: PreTrainedTokenizerBase, messages: list[dict], prompt: bool) -> str:
    return tokenizer.apply_chat_template(messages, tokenize=False, add_generation_prompt=prompt)


def encode(
    tokenizer: PreTrainedTokenizerBase, conversation: list[dict], placeholder: str,
    has_action: bool = True,
) -> Encoded:  # fmt: skip
    """Token ids and labels of a whole conversation; every answer turn is supervised.

    The answer spans are found on the rendered text (prefix renderings, no tokenizing), then the
    whole text is tokenized once with offsets: a token is supervised when it starts inside a span.
    """
    messages = to_messages(conversation, placeholder)
    full = _text(tokenizer, messages, prompt=False)
    spans = []
    for j, m in enumerate(messages):
        if m["role"] != "assistant":
            continue
        prompt = _text(tokenizer, messages[:j], prompt=True)
        answered = _text(tokenizer, messages[: j + 1], prompt=False)
        if not (full.startswith(prompt) and full.startswith(answered)):
            raise ValueError(
                f"turn {j}: the tokenizer's chat template does not render a conversation's "
                "turns as prefixes of the whole; answer spans cannot be found"
            )
        spans.append((len(prompt), len(answered)))
    enc = tokenizer(full, add_special_tokens=False, return_offsets_mapping=True)
    ids, labels, start = list(enc["input_ids"]), [IGNORE] * len(enc["input_ids"]), -1
    k = 0
    for i, (begin, _) in enumerate(enc["offset_mapping"]):
        while k < len(spans) and begin >= spans[k][1]:
            k += 1
        if k < len(spans) and spans[k][0] <= begin:
            labels[i] = ids[i]
            if k == len(spans) - 1 and start < 0:
                start = i
    n_images = sum(t["value"].count(IMAGE) for t in conversation)
    return Encoded(ids, labels, start if has_action else -1, n_images)


def action_token_ids(tokenizer: PreTrainedTokenizerBase) -> list[int]:
    """The id of each action name (Habitat's order); each must be one token of its own."""
    ids = []
    for name in ACTION_NAMES:
        tokens = tokenizer.encode(name, add_special_tokens=False)
        if len(tokens) != 1 or tokens[0] == tokenizer.unk_token_id:
            raise ValueError(
                f"the action name {name!r} is {len(tokens)} tokens {tokens} in this tokenizer; "
                "the 6-way action loss needs one token per action (add them with "
                "tokenizer.add_tokens and resize the model's embeddings)"
            )
        ids.append(tokens[0])
    if len(set(ids)) != len(ids):
        raise ValueError(f"the action names share token ids {ids}")
    return ids


def ensure_action_tokens(model, tokenizer: PreTrainedTokenizerBase) -> list[int]:
    """Add the six action names as tokens when they are not one token each (a real BPE
    tokenizer splits "move_forward"), resizing the model's embeddings; the ids added (empty
    when nothing was needed). Their embedding rows are new: stage 1 trains them."""
    try:
        action_token_ids(tokenizer)
        return []
    except ValueError:
        pass
    tokenizer.add_tokens(list(ACTION_NAMES))
    model.resize_token_embeddings(len(tokenizer))
    return action_token_ids(tokenizer)


def questions(variant: str, target: str) -> list[str]:
    """The fixed questions of a variant for one target, in order (the policy inserts them)."""
    template = pr.load_template(variant)
    fields = {"target": target, "actions": pr.allowed_actions_text()}
    return [t.question.format_map(_Partial(fields)) for t in template.turns]


class _Partial(dict):
    """format_map helper: question fields other than target and actions are refused."""

    def __missing__(self, key: str) -> str:
        raise ValueError(
            f"a question uses the field {{{key}}}; questions may use only "
            "{target} and {actions}, the answers' fields are not known before"
        )
