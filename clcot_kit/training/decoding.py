"""The rows of a ChainPolicy batch, fed in lockstep with per-row masks and positions.

At every forward each row gets the same number of new slots: a chunk is left-padded to the
batch's longest, and a row whose answer has ended feeds masked padding while the others decode
(or, in `CachedRows`, leaves the decode steps until the next chunk). Positions count each row's
real tokens only, so what a row sees does not depend on the batch.

- `Rows`: any model, through its own forward and transformers' cache (the tests' scripted
  fake model goes this way);
- `CachedRows`: an InternVL model with a Qwen2 decoder (`supports`), with a cache of its own
  and the decoder written out (`Decoder`): what a profile of one `act` at batch 64 showed to
  cost more than the model's arithmetic (issue 12; benchmarks/training_speed.py measures both).
"""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import torch
from torch.nn import functional as F
from transformers import InternVLForConditionalGeneration
from transformers.integrations.sdpa_attention import sdpa_attention_forward
from transformers.models.qwen2.modeling_qwen2 import Qwen2Model


def supports(model) -> bool:
    """Whether `CachedRows` can run `model`: an InternVL model (or a PEFT model around one) with
    a Qwen2 decoder (what `Decoder` writes out) of full-attention layers attending with sdpa (the
    mask built here is sdpa's boolean one; eager attention would add it)."""
    base = model.get_base_model() if hasattr(model, "get_base_model") else model
    if not isinstance(base, InternVLForConditionalGeneration):
        return False
    text = base.config.text_config
    layers = set(getattr(text, "layer_types", None) or ["full_attention"])
    return (
        isinstance(base.model.language_model, Qwen2Model)
        and layers == {"full_attention"}
        and text._attn_implementation == "sdpa"
    )


def inference_copy(model) -> torch.nn.Module:
    """The model `CachedRows` runs: a copy of `model`'s weights as they are now, a PEFT model's
    adapters merged into it (a LoRA projection costs three matmuls and Python at every step,
    merged one). The caller's model stays as it is, and training it further changes nothing."""
    model = copy.deepcopy(model)
    return (model.merge_and_unload() if hasattr(model, "merge_and_unload") else model).eval()


class Decoder:
    """The Qwen2 decoder of an InternVL model written out, for every forward after the prefill.

    The same arithmetic as transformers' Qwen2Model and Qwen2DecoderLayer (its sdpa function), so
    the logits are equal (tests/test_policy.py), without their per-call wrappers, which at this
    size cost more than the arithmetic. q, k, v and gate, up are one matmul each (their weights
    stacked), rotary is applied to q and k at once, its cos and sin come from a table."""

    @torch.no_grad()
    def __init__(self, model: InternVLForConditionalGeneration):
        lm = model.model.language_model
        self.embed, self.norm, self.head = lm.embed_tokens, lm.norm, model.lm_head.weight
        self.rotary, self.cos, self.sin = lm.rotary_emb, None, None
        self.layers = []
        for layer in lm.layers:
            attn, mlp = layer.self_attn, layer.mlp
            q, k, v = attn.q_proj, attn.k_proj, attn.v_proj
            self.layers.append(SimpleNamespace(
                attn=attn, norm=layer.input_layernorm, post_norm=layer.post_attention_layernorm,
                qkv=torch.cat([q.weight, k.weight, v.weight]),
                qkv_bias=torch.cat([q.bias, k.bias, v.bias]),
                split=(q.out_features + k.out_features, v.out_features), o=attn.o_proj.weight,
                heads=q.out_features // attn.head_dim, half=attn.head_dim // 2,
                gate_up=torch.cat([mlp.gate_proj.weight, mlp.up_proj.weight]),
                act=mlp.act_fn, down=mlp.down_proj.weight,
            ))  # fmt: skip

    def __call__(self, ids: torch.Tensor, positions: torch.Tensor, mask: torch.Tensor, cache):
        """The last position's logits (B, V) of `ids` (B, Q) at `positions`; `cache.update`
        stores and returns each layer's keys and values."""
        x = self.embed(ids)
        cos, sin = self._rotary(positions)
        for i, p in enumerate(self.layers):
            b, q, _ = x.shape
            heads = (b, q, -1, p.attn.head_dim)
            qk, v = F.linear(_rms(p.norm, x), p.qkv, p.qkv_bias).split(p.split, dim=-1)
            # rotary on q and k together: apply_rotary_pos_emb's arithmetic, element by element
            qk = qk.view(heads).transpose(1, 2)
            qk = qk * cos + torch.cat((-qk[..., p.half :], qk[..., : p.half]), dim=-1) * sin
            k, v = cache.update(qk[:, p.heads :], v.view(heads).transpose(1, 2), i)
            # queries in the cache's dtype: sdpa wants one dtype (bfloat16 reads half the bytes)
            o, _ = sdpa_attention_forward(
                p.attn, qk[:, : p.heads].to(k.dtype), k, v, mask, scaling=p.attn.scaling
            )
            x = x + F.linear(o.reshape(b, q, -1).to(x.dtype), p.o)
            gate, up = F.linear(_rms(p.post_norm, x), p.gate_up).chunk(2, dim=-1)
            x = x + F.linear(p.act(gate) * up, p.down)
        return F.linear(_rms(self.norm, x[:, -1]), self.head)

    def _rotary(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """cos and sin (B, 1, Q, head dim) from a table grown on demand (position by position the
        rotary module's own values)."""
        if self.cos is None or int(positions.max()) >= len(self.cos):
            size = max(512, 2 * int(positions.max()) + 1)
            cos, sin = self.rotary(self.head[:1], torch.arange(size)[None])
            self.cos, self.sin = cos[0], sin[0]
        return self.cos[positions][:, None], self.sin[positions][:, None]


def _rms(norm, x: torch.Tensor) -> torch.Tensor:
    """Qwen2RMSNorm's forward (float32: its dtype casts are no-ops)."""
    variance = x.pow(2).mean(-1, keepdim=True)
    return norm.weight * (x * torch.rsqrt(variance + norm.variance_epsilon))


class Rows:
    """Lockstep rows through the model's own forward and cache: works for any model that takes
    input_ids, attention_mask, position_ids, pixel_values, cache (the path tests' fakes use)."""

    def __init__(self, model, rows: int, pad: int, end: int):
        self.model, self.pad, self.end, self.cache = model, pad, end, None
        self.mask = torch.zeros((rows, 0), dtype=torch.long)  # (B, T) real token = 1
        self.pos = torch.zeros(rows, dtype=torch.long)  # real tokens so far, per row

    def feed(self, chunks: list[list[int]], pixels=None, closing=None) -> torch.Tensor:
        """Append each row's tokens (left-padded to one length); the next-token logits (B, V).
        `closing` rows get the end-of-turn token first (their answer was cut)."""
        if closing is not None:
            chunks = [([self.end] if c else []) + k for k, c in zip(chunks, closing, strict=True)]
        lengths = np.array([len(c) for c in chunks])
        width = max(1, int(lengths.max()))
        ids = np.full((len(chunks), width), self.pad, dtype=np.int64)
        for i, c in enumerate(chunks):
            ids[i, width - len(c) :] = c
        new = np.arange(width)[None, :] >= width - lengths[:, None]
        return self._forward(torch.from_numpy(ids), torch.from_numpy(new), pixels)

    def step(self, tokens: torch.Tensor, live: torch.Tensor) -> torch.Tensor:
        """One token per live row, masked padding for the others; the next-token logits (B, V)."""
        ids = torch.where(live, tokens, self.pad)
        return self._forward(ids[:, None], live[:, None], None)

    def _forward(self, ids: torch.Tensor, new: torch.Tensor, pixels) -> torch.Tensor:
        positions = (self.pos[:, None] + new.cumsum(dim=1) - 1).clamp(min=0)
        self.mask = torch.cat([self.mask, new.long()], dim=1)
        out = self.model(input_ids=ids, attention_mask=self.mask, position_ids=positions,
                         pixel_values=pixels, cache=self.cache, use_cache=True,
                         logits_to_keep=1)  # fmt: skip
        cache = getattr(out, "cache", None)  # transformers 5 names it cache; 4.x past_key_values
        self.cache = cache if cache is not None else getattr(out, "past_key_values", None)
        self.pos += new.sum(dim=1)
        return out.logits[:, -1]


class CachedRows(Rows):
    """Lockstep rows of an InternVL model (`supports`; LoRA merged by `inference_copy`):

    - keys and values go into per-layer buffers preallocated at the longest the rows can get,
      read by attention as views up to the current length, stored as `dtype` (bfloat16: the
      values rounded to 8 significant bits, half the bytes each decode step's attention reads,
      the policy's largest cost; attention accumulates in float32, the rest stays float32).
      transformers' DynamicCache concatenates, i.e. copies the whole cache, at every step and
      layer: the largest cost at batch 64. The buffers are kept in `store` for the next batch
      (no new pages to fault in);
    - the attention mask is a view of a preallocated row mask, handed to the prefill as
      transformers' mask dict, which it takes as built (it otherwise rebuilds a 4D mask from the
      2D one at every forward);
    - transformers' InternVL model runs the prefill (it puts the image features in place of the
      image tokens), `Decoder` every later forward;
    - about half of the lockstep row-steps are padding of rows whose answer has ended: when at
      most half of the working rows are live, the live ones are copied into a smaller working
      cache (`_narrow`), written back when the answer ends (`_widen`). A row that left feeds
      nothing; its slots stay masked, as its padding would have been.

    The object is its own cache: transformers' attention calls `update`.
    """

    def __init__(
        self, model, decoder: Decoder, rows: int, pad: int, end: int, capacity: int,
        store: list[torch.Tensor] | None = None, dtype: torch.dtype = torch.float32,
    ):  # fmt: skip
        super().__init__(model, rows, pad, end)
        self.decoder, self.store = decoder, [] if store is None else store
        self.dtype, self.upcast = dtype, False  # upcast: transformers' attention reads the cache
        self.capacity, self.length, self.synced = capacity, 0, 0
        self.slots_read = 0
        """Cache slots attention has read so far, per layer: working rows x length, summed over
        forwards (times layers x keys and values x hidden: the bytes a decode step must move)."""
        self.mask = torch.zeros((rows, capacity), dtype=torch.bool)
        self.keys: list[torch.Tensor] = []  # per layer (B, heads, capacity, head dim)
        self.values: list[torch.Tensor] = []
        self.rows: torch.Tensor | None = None  # the working rows; None: all, in the full buffers
        self.work = self.mask, self.keys, self.values

    def feed(self, chunks: list[list[int]], pixels=None, closing=None) -> torch.Tensor:
        self._widen()
        return super().feed(chunks, pixels, closing)

    def step(self, tokens: torch.Tensor, live: torch.Tensor) -> torch.Tensor:
        self._narrow(live)
        if self.rows is None:
            return super().step(tokens, live)
        logits = super().step(tokens[self.rows], live[self.rows])
        out = logits.new_zeros((len(tokens), logits.shape[1]))  # rows that left: never read
        out[self.rows] = logits
        return out

    def update(self, keys: torch.Tensor, values: torch.Tensor, layer: int, **kwargs):
        """Store a layer's new keys and values (the last slots); all of them so far."""
        work_keys, work_values = self.work[1], self.work[2]
        if layer == len(work_keys):  # the first forward (the full buffers are the working ones)
            shape = (keys.shape[0], keys.shape[1], self.capacity, keys.shape[3])
            work_keys.append(self._buffer(2 * layer, shape))
            work_values.append(self._buffer(2 * layer + 1, shape))
        start = self.length - keys.shape[2]
        work_keys[layer][:, :, start : self.length] = keys
        work_values[layer][:, :, start : self.length] = values
        keys = work_keys[layer][:, :, : self.length]
        values = work_values[layer][:, :, : self.length]
        if self.upcast:  # the prefill: transformers' attention takes the queries' dtype only
            return keys.float(), values.float()
        return keys, values

    def _buffer(self, i: int, shape: tuple[int, ...]) -> torch.Tensor:
        """The store's i-th buffer cut to `shape` (replaced by a bigger one when it is smaller).
        Slots a row never writes (after it left the working rows) are read by attention with
        weight 0, which gives 0 only from a finite number: new buffers are zeros, old ones hold
        a previous batch's keys and values."""
        if i == len(self.store):
            self.store.append(torch.zeros(0, 0, 0, 0))
        have = self.store[i].shape
        if (
            any(h < w for h, w in zip(have, shape, strict=True))
            or self.store[i].dtype != self.dtype
        ):
            size = [max(h, w) for h, w in zip(have, shape, strict=True)]
            self.store[i] = torch.zeros(size, dtype=self.dtype)
        return self.store[i][: shape[0], :, : shape[2]]

    def _forward(self, ids: torch.Tensor, new: torch.Tensor, pixels) -> torch.Tensor:
        pos = self.pos if self.rows is None else self.pos[self.rows]
        positions = (pos[:, None] + new.cumsum(dim=1) - 1).clamp(min=0)
        start, self.length = self.length, self.length + ids.shape[1]
        self.slots_read += ids.shape[0] * self.length
        self.work[0][:, start : self.length] = new
        mask = self._attention(start)
        if pixels is None:
            logits = self.decoder(ids, positions, mask, cache=self)
        else:  # transformers' InternVL model puts the image features in place of image tokens
            self.upcast = self.dtype != torch.float32
            out = self.model.model(input_ids=ids, pixel_values=pixels, position_ids=positions,
                                   attention_mask={"full_attention": mask}, cache=self,
                                   use_cache=True)  # fmt: skip
            self.upcast = False
            logits = self.model.lm_head(out.last_hidden_state[:, -1])
        if self.rows is None:
            self.pos += new.sum(dim=1)
        else:
            self.pos.index_add_(0, self.rows, new.sum(dim=1))
        return logits

    def _attention(self, start: int) -> torch.Tensor:
        """The (rows, 1, new, length) boolean mask of the slots from `start` on."""
        visible = self.work[0][:, None, None, : self.length]
        if self.length - start == 1:
            return visible
        query = torch.arange(start, self.length)[:, None]
        key = torch.arange(self.length)[None, :]
        # causal inside the chunk, as transformers builds it: a left-padding query with no key
        # at all gets zeros from sdpa (torch >= 2.5), never read by a real token
        return visible & (key <= query)

    def _narrow(self, live: torch.Tensor) -> None:
        """When at most half of the working rows are live, only the live ones go on working."""
        working = live if self.rows is None else live[self.rows]
        if int(working.sum()) > len(working) // 2:
            return
        self._flush()
        self.rows = torch.nonzero(live).flatten()  # a row that ended stays ended: all working
        mask, keys, values = self.mask, self.keys, self.values
        self.work = (mask.index_select(0, self.rows), [k.index_select(0, self.rows) for k in keys],
                     [v.index_select(0, self.rows) for v in values])  # fmt: skip

    def _widen(self) -> None:
        """All rows work again, in the full buffers (before a chunk: every row feeds it)."""
        if self.rows is not None:
            self._flush()
            self.rows, self.work = None, (self.mask, self.keys, self.values)

    def _flush(self) -> None:
        """Write the working rows' slots since the last flush back into the full buffers."""
        if self.rows is not None:
            span = slice(self.synced, self.length)
            self.mask[self.rows, span] = self.work[0][:, span]
            for full, work in zip(
                self.keys + self.values, self.work[1] + self.work[2], strict=True
            ):
                full[self.rows, :, span] = work[:, :, span]
        self.synced = self.length
