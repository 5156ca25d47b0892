"""The learnability study's classifiers and closed-loop policies (issue 12, section 0).

One small torch model (`LearnabilityNet`) whose inputs are switched by an `InputSet`: the frame
and target; plus the last k actions (embedded); plus the last k frames (stacked as extra image
channels, so the first convolution can compare consecutive views); plus the chain (a bag of the
hcot answers' words). The model is deliberately small (a 3-layer CNN of 3x3 convolutions at
32x32, ~0.2 M parameters) so that each input set trains in 1-2.5 minutes on one shared core: the
question is what the inputs carry, not how far a big model can push them.

Closed loop, `ClassifierPolicy` keeps its *own* history (its actions, its frames) and reads only
the observation's `rgb` and `objectgoal`: no simulator truth, and not `info`. The chain input set
has no closed-loop version: its chain is written by the annotator, which reads the simulator (the
detector's truth, the planner's map), so a policy cannot have it without the VLM that is to be
trained. `ForwardPolicy` ("imitate forward", the majority class) and `LookupPolicy` (the
last-k-actions lookup, which sees no frame at all) are the floors.
"""

from __future__ import annotations

import io
import json
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from clcot_kit.core import layout
from clcot_kit.core.actions import MOVE_FORWARD, N_ACTIONS, STOP
from clcot_kit.core.config import Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.sim.agents import outcome_records, run_lockstep
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.training.learnability import NONE, LookupBaseline, StudyTable, observed_frames

OBS_KEYS = ("rgb", "objectgoal")
"""The observation keys a classifier policy reads (a subset of rgb, depth, gps, compass,
objectgoal); an input set with `depth` reads `depth` too (`ClassifierPolicy.reads`)."""


@dataclass(frozen=True)
class InputSet:
    """What a classifier sees besides nothing: each field switches one input on."""

    name: str
    k_actions: int = 0
    """How many previous actions (0: none)."""
    k_frames: int = 0
    """How many previous frames, stacked with the current one as image channels (0: none)."""
    chain: bool = False
    """The hcot answers before the action, as a bag of words (no closed-loop version)."""
    frame: bool = True
    """The current frame."""
    target: bool = True
    """The target category."""
    depth: bool = False
    """Each frame's depth as a fourth channel (`learnability.observed_frames`); needs a table
    whose frames have it. The reactive demonstrator turns 0.6 m before an obstacle, and a wall
    nearer than ~1.1 m hides the floor at its foot from the camera (0.88 m high, 79° square
    view on `small`): in RGB alone, a wall at 0.3 m and one at 1 m can look alike."""

    @property
    def channels(self) -> int:
        """Image channels per frame."""
        return 4 if self.depth else 3


INPUT_SETS = (
    InputSet("frame+target"),
    InputSet("+actions", k_actions=4),
    InputSet("+frames", k_frames=4),
    InputSet("+actions+frames", k_actions=4, k_frames=4),
    InputSet("+chain", chain=True),
)
"""The study's input sets. k = 4 was fixed before measuring (`benchmarks/learnability.py
--k-sweep` measures 1, 2, 4, 6 for the actions)."""


@dataclass(frozen=True)
class TrainConfig:
    """How every classifier of the study is trained (the same for all input sets)."""

    epochs: int = 6
    """A fixed count, not early-stopped on the held-out scenes (that would tune on the test)."""
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    """Seeds the weights and the batch order: the same seed gives the same predictions."""
    stop_weight: float = 1.0
    """Cross-entropy weight of the stop class (the others have 1). A demonstration stops once, so
    stop is ~0.2% of the labels; 1 is the plain loss the study reports."""


class LearnabilityNet(nn.Module):
    """Frame CNN + target embedding + action-history embedding + chain bag -> 6 logits."""

    def __init__(self, inputs: InputSet, size: int, vocab_size: int = 0) -> None:
        super().__init__()
        self.inputs, width = inputs, 0
        if inputs.frame:
            channels = inputs.channels * (1 + inputs.k_frames)
            self.cnn = nn.Sequential(
                nn.Conv2d(channels, 32, 3, 2, 1), nn.ReLU(),
                nn.Conv2d(32, 64, 3, 2, 1), nn.ReLU(),
                nn.Conv2d(64, 64, 3, 2, 1), nn.ReLU(),
                nn.Flatten(), nn.Linear(64 * (size // 8) ** 2, 128), nn.ReLU(),
            )  # fmt: skip
            width += 128
        if inputs.target:
            self.target = nn.Embedding(len(layout.CATEGORIES), 16)
            width += 16
        if inputs.k_actions:
            self.actions = nn.Embedding(N_ACTIONS + 1, 8)  # + the NONE padding token
            width += 8 * inputs.k_actions
        if inputs.chain:
            self.chain = nn.Sequential(nn.Linear(vocab_size, 64), nn.ReLU())
            width += 64
        if width == 0:
            raise ValueError(f"input set {inputs.name!r} switches every input off")
        self.head = nn.Sequential(nn.Linear(width, 128), nn.ReLU(), nn.Linear(128, N_ACTIONS))

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = []
        if self.inputs.frame:
            parts.append(self.cnn(batch["frames"]))
        if self.inputs.target:
            parts.append(self.target(batch["targets"]))
        if self.inputs.k_actions:
            parts.append(self.actions(batch["prev_actions"]).flatten(1))
        if self.inputs.chain:
            parts.append(self.chain(batch["chain"]))
        return self.head(torch.cat(parts, dim=1))


def encode(
    frames: np.ndarray, targets: np.ndarray, prev_actions: np.ndarray, chain: np.ndarray | None
) -> dict[str, torch.Tensor]:
    """Model inputs from arrays: frames (B, 1 + kf, 3, S, S) uint8 (current first), targets (B,),
    prev_actions (B, ka) (most recent first), chain (B, V) or None. The table and the closed-loop
    policy both go through here, so training and acting see the same numbers."""
    b, n, c, s, _ = frames.shape
    pixels = torch.from_numpy(frames.reshape(b, n * c, s, s)).float().div_(255.0).sub_(0.5)
    batch = {
        "frames": pixels,
        "targets": torch.from_numpy(np.ascontiguousarray(targets, np.int64)),
        "prev_actions": torch.from_numpy(np.ascontiguousarray(prev_actions, np.int64)),
    }
    if chain is not None:
        batch["chain"] = torch.from_numpy(chain)
    return batch


def table_batch(
    table: StudyTable, rows: np.ndarray, inputs: InputSet, bags: np.ndarray | None
) -> dict[str, torch.Tensor]:
    """The model inputs of some table rows (`bags`: the table's chain_bags(), or None)."""
    if table.frames.shape[1] < inputs.channels:
        raise ValueError(
            f"input set {inputs.name!r} reads depth, but the table's frames have "
            f"{table.frames.shape[1]} channels (RGB only): build the table with depth=True"
        )
    frames = table.frames[table.frame_index[rows, : 1 + inputs.k_frames], : inputs.channels]
    chain = bags[rows] if inputs.chain else None
    return encode(frames, table.targets[rows], table.prev_actions[rows, : inputs.k_actions], chain)


@dataclass
class Classifier:
    """A trained model with what it needs to be used again."""

    net: LearnabilityNet
    inputs: InputSet
    size: int
    vocab_size: int
    train_seconds: float = 0.0
    losses: list[float] = field(default_factory=list)
    """Mean training loss per epoch."""


class OneThread:
    """torch on one thread while training (NOTES.md: two threads under contention are 10x
    slower), restoring the caller's setting afterwards."""

    def __enter__(self) -> None:
        self.before = torch.get_num_threads()
        torch.set_num_threads(1)

    def __exit__(self, *exc: object) -> None:
        torch.set_num_threads(self.before)


def fit(
    table: StudyTable, rows: np.ndarray, inputs: InputSet, cfg: TrainConfig = TrainConfig()
) -> Classifier:
    """Train a classifier of `inputs` on the table's `rows` (plain cross-entropy, AdamW)."""
    start = time.perf_counter()
    with OneThread():
        torch.manual_seed(cfg.seed)
        size = table.frames.shape[-1]
        net = LearnabilityNet(inputs, size, len(table.vocab))
        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        bags = table.chain_bags() if inputs.chain else None
        labels = torch.from_numpy(table.labels)
        order_rng = np.random.default_rng(cfg.seed)
        losses = []
        for _ in range(cfg.epochs):
            losses.append(
                _epoch(net, opt, table, order_rng.permutation(rows), inputs, bags, labels, cfg)
            )
    return Classifier(
        net.eval(), inputs, size, len(table.vocab), time.perf_counter() - start, losses
    )


def _epoch(net, opt, table, rows, inputs, bags, labels, cfg: TrainConfig) -> float:
    net.train()
    total = 0.0
    for i in range(0, len(rows), cfg.batch_size):
        batch_rows = rows[i : i + cfg.batch_size]
        weight = torch.ones(N_ACTIONS)
        weight[STOP] = cfg.stop_weight
        loss = nn.functional.cross_entropy(
            net(table_batch(table, batch_rows, inputs, bags)), labels[batch_rows], weight=weight
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
        total += loss.item() * len(batch_rows)
    return total / max(len(rows), 1)


def save_classifier(model: Classifier, path: str | Path) -> Path:
    """Write a classifier (weights and what rebuilds it) as one torch file, atomically."""
    buffer = io.BytesIO()
    meta = {"inputs": asdict(model.inputs), "size": model.size, "vocab_size": model.vocab_size,
            "train_seconds": model.train_seconds, "losses": model.losses}  # fmt: skip
    torch.save({"meta": json.dumps(meta), "state": model.net.state_dict()}, buffer)
    return write_atomic(path, buffer.getvalue())


def load_classifier(path: str | Path) -> Classifier:
    """A classifier written by `save_classifier`."""
    blob = torch.load(path, weights_only=True)
    meta = json.loads(blob["meta"])
    inputs = InputSet(**meta["inputs"])
    net = LearnabilityNet(inputs, meta["size"], meta["vocab_size"])
    net.load_state_dict(blob["state"])
    return Classifier(net.eval(), inputs, meta["size"], meta["vocab_size"],
                      meta["train_seconds"], meta["losses"])  # fmt: skip


def predict(model: Classifier, table: StudyTable, rows: np.ndarray) -> np.ndarray:
    """(len(rows), 6) action probabilities."""
    bags = table.chain_bags() if model.inputs.chain else None
    out = []
    with OneThread(), torch.no_grad():
        for i in range(0, len(rows), 512):
            logits = model.net(table_batch(table, rows[i : i + 512], model.inputs, bags))
            out.append(torch.softmax(logits, dim=1).numpy())
    return np.concatenate(out) if out else np.zeros((0, N_ACTIONS), np.float32)


# ---- closed loop -------------------------------------------------------------------------------
class SlotPolicy:
    """A policy with one history per *slot*, so one model call can act for many envs at once.

    `reset(episode)` / `act(obs, info)` are the one-env interface of `sim.agents.run_episodes`
    (slot 0); `closed_loop` runs many envs in lockstep (`sim.agents.run_lockstep`) through
    `start(n)`, `reset_slot(i, index)` and `act_slots(observations, slots)`. Subclasses say what
    a fresh history is (`fresh`) and how to act (`act_slots`); none of them reads `info`."""

    name = "policy"

    def fresh(self):
        return None

    def start(self, n: int) -> None:
        self.slots = [self.fresh() for _ in range(n)]

    def reset_slot(self, i: int, index: int = 0) -> None:
        self.slots[i] = self.fresh()

    def reset(self, episode: EpisodeRecord) -> None:
        self.start(1)

    def act(self, obs: dict, info: dict) -> int:
        return self.act_slots([obs], [0])[0]

    def act_slots(self, observations: list[dict], slots: list[int]) -> list[int]:
        raise NotImplementedError


class ClassifierPolicy(SlotPolicy):
    """A trained classifier acting in the env, on its own history of actions and frames.

    At the start of an episode the history is padded as in training (the `NONE` action, black
    frames). Reads `obs["rgb"]` and `obs["objectgoal"]` only, and `obs["depth"]` for an input
    set with `depth` (`reads`); never `info`. Greedy (argmax)."""

    def __init__(self, model: Classifier, name: str | None = None) -> None:
        if model.inputs.chain:
            raise ValueError(
                "the chain input set has no closed-loop version: its chain comes from the "
                "annotator, which reads the simulator"
            )
        self.model, self.name = model, name or model.inputs.name
        self.reads = (*OBS_KEYS, "depth") if model.inputs.depth else OBS_KEYS

    def fresh(self) -> tuple[deque, deque]:
        """(previous frames, previous actions), most recent first."""
        inputs = self.model.inputs
        return deque(maxlen=inputs.k_frames), deque(maxlen=inputs.k_actions)

    def act_slots(self, observations: list[dict], slots: list[int]) -> list[int]:
        inputs = self.model.inputs
        now = observed_frames(observations, self.model.size, inputs.depth)
        black = np.zeros_like(now[0])
        frames, actions = [], []
        for frame, slot in zip(now, slots, strict=True):
            past, acted = self.slots[slot]
            frames.append([frame, *past, *[black] * (inputs.k_frames - len(past))])
            actions.append([*acted, *[NONE] * (inputs.k_actions - len(acted))])
        targets = np.array([int(o["objectgoal"][0]) for o in observations], np.int64)
        batch = encode(
            np.array(frames), targets, np.array(actions, np.int64).reshape(len(slots), -1), None
        )
        with torch.inference_mode():
            chosen = self.model.net(batch).argmax(dim=1).tolist()
        for frame, slot, action in zip(now, slots, chosen, strict=True):
            self.slots[slot][0].appendleft(frame)
            self.slots[slot][1].appendleft(action)
        return chosen


class ForwardPolicy(SlotPolicy):
    """ "Imitate forward": always move_forward, the label's majority class. It never calls stop,
    so it can never succeed (success needs a stop): the floor of a policy that learned nothing."""

    name = "imitate forward"

    def act_slots(self, observations: list[dict], slots: list[int]) -> list[int]:
        return [MOVE_FORWARD] * len(slots)


class LookupPolicy(SlotPolicy):
    """The last-k-actions lookup acting on its own actions: no frame, so the same action
    sequence in every episode (how much the history alone is worth in closed loop)."""

    def __init__(self, lookup: LookupBaseline, name: str | None = None) -> None:
        self.lookup, self.name = lookup, name or f"lookup last {lookup.k} actions"

    def fresh(self) -> list[int]:
        return [NONE] * self.lookup.k

    def act_slots(self, observations: list[dict], slots: list[int]) -> list[int]:
        keys = np.array([self.slots[s] for s in slots], np.int64).reshape(len(slots), -1)
        chosen = self.lookup.predict(keys).tolist()
        for slot, action in zip(slots, chosen, strict=True):
            self.slots[slot] = [action, *self.slots[slot][:-1]]
        return chosen


def closed_loop(
    preset: Preset, policy: SlotPolicy, episodes: list[EpisodeRecord], n_envs: int = 32
) -> list[dict]:
    """Run a policy on the episodes under the task's step limit, `n_envs` envs in lockstep
    (`sim.agents.run_lockstep`: one model call per step for all of them; one call per env per
    step was 3-6x slower on `small`): per-episode outcome records in episode order, the input
    of `metrics.summarize`."""
    with OneThread():
        trajectories = run_lockstep(
            lambda: ObjectNavEnv(preset, split="val"), policy, episodes, n_envs,
            progress=False, desc=policy.name,
        )  # fmt: skip
    return outcome_records(trajectories)
