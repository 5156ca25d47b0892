"""The learned detector of the perception gap: a small U-Net that labels every pixel (issue 11).

Input per frame: 8 channels, (8, H, W): RGB / 255, the same with the fog undone (times
1 + fog * depth, the camera's law), depth / max_depth and the pixel's height above the floor /
wall height (`perception.pixel_height`, from depth and the known pitch), so shape and
height cues are as available to it as to the colour lookup. The net works on frames shrunk by
`CnnConfig.downsample` (area average); its logits are upsampled back to the frame for scoring.
Output: 22 logits per pixel, background and the 21 categories; `perception.instances_from_semantic`
turns the argmax into instances, exactly as for the lookup.

Architecture: `CnnConfig.levels` resolutions (w, 2w, 4w, ... channels; 3x3 convolutions, batch
norm, ReLU), a dilated bottleneck for context (a pixel must see its whole object to tell a
2 m sofa from a 0.5 m chair of the same colours), bilinear upsampling with skip connections.
Training: AdamW with a one-cycle schedule (warm-up, then cosine decay), a pixel cross-entropy
with inverse-frequency class weights (`CnnConfig.class_balance`) and background weighted down
(`CnnConfig.background_weight`), whole (shrunk) frames or crops, horizontal flips. Prediction:
class probabilities averaged over each depth-connected object region (`CnnConfig.region_vote`).
Deterministic: one thread, `torch.manual_seed(seed)`, crops and flips from a seeded numpy
Generator, so the same frames and seed give the same weights.

Import torch only through this module, and import the module lazily (it loads torch).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy import ndimage
from torch import nn
from tqdm.auto import tqdm

from clcot_kit.core import layout
from clcot_kit.core.config import Preset
from clcot_kit.sim.perception import CnnConfig, FrameSet, depth_edges

N_CLASSES = len(layout.CATEGORIES) + 1
N_INPUTS = 8
SMOOTHING = 5
"""Side of the square over which predicted class probabilities are averaged, frame pixels
(odd), when `CnnConfig.region_vote` is off."""
MAX_CLASS_WEIGHT = 10.0
"""Cap on an inverse-frequency class weight (relative to the mean category), so a category
seen in a handful of frames does not dominate the loss."""


def inputs(frames: FrameSet, preset: Preset) -> np.ndarray:
    """(N, 8, H, W) float32 network input of a frame set, at frame resolution."""
    rgb = frames.rgb.astype(np.float32).transpose(0, 3, 1, 2) / 255.0
    depth = frames.depth[:, None] / preset.camera.max_depth
    unfogged = rgb * (1.0 + preset.camera.fog * frames.depth[:, None])  # the camera's own fog law
    height = frames.height[:, None] / preset.house.wall_height
    channels = [rgb, unfogged, depth, np.clip(height, -1.0, 2.0)]
    return np.concatenate(channels, axis=1).astype(np.float32)


def _shrink(x: torch.Tensor, factor: int) -> torch.Tensor:
    """(N, C, H, W) -> (N, C, H / factor, W / factor) area average (no-op for factor 1)."""
    return x if factor == 1 else nn.functional.avg_pool2d(x, factor, ceil_mode=True)


def _conv(cin: int, cout: int, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class SegmentationNet(nn.Module):
    """A U-Net of `levels` resolutions with a dilated bottleneck; (B, 8, H, W) -> (B, 22, H, W)
    logits. The top level gets one convolution in and one out (it costs most per channel);
    each deeper level two, at twice the channels (capped at 4w)."""

    def __init__(self, width: int = 16, levels: int = 3) -> None:
        super().__init__()
        widths = [min(width * 2**i, 4 * width) for i in range(levels)]
        self.stem = _conv(N_INPUTS, widths[0])
        pairs = zip(widths[:-1], widths[1:], strict=True)
        self.down = nn.ModuleList(nn.Sequential(_conv(a, b), _conv(b, b)) for a, b in pairs)
        c = widths[-1]
        self.context = nn.Sequential(_conv(c, c, 2), _conv(c, c, 4))
        self.up = nn.ModuleList(
            _conv(widths[i + 1] + widths[i], widths[i]) for i in reversed(range(levels - 1))
        )
        self.head = nn.Conv2d(widths[0], N_CLASSES, 1)
        self.pool = nn.MaxPool2d(2, ceil_mode=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = [self.stem(x)]
        for block in self.down:
            skips.append(block(self.pool(skips[-1])))
        y = self.context(skips.pop())
        for block in self.up:
            skip = skips.pop()
            y = block(torch.cat([_up(y, skip), skip], 1))
        return self.head(y)


def _up(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return nn.functional.interpolate(x, size=like.shape[-2:], mode="bilinear", align_corners=False)


def class_weights(semantic: np.ndarray, cfg: CnnConfig) -> torch.Tensor:
    """(22,) loss weights: categories by (mean category pixel share / own share) **
    `class_balance`, capped at `MAX_CLASS_WEIGHT` (absent ones get the cap: they cost
    nothing); background `background_weight`."""
    counts = np.bincount(semantic.ravel(), minlength=N_CLASSES)[1:].astype(np.float64)
    present = counts > 0
    ratio = np.full(len(counts), MAX_CLASS_WEIGHT)
    ratio[present] = (counts[present].mean() / counts[present]) ** cfg.class_balance
    weight = np.concatenate([[cfg.background_weight], np.minimum(ratio, MAX_CLASS_WEIGHT)])
    return torch.tensor(weight, dtype=torch.float32)


def train_cnn(
    frames: FrameSet, preset: Preset, cfg: CnnConfig, seed: int = 0
) -> tuple[SegmentationNet, list[float]]:
    """Train a `SegmentationNet` on `frames` (their `semantic` maps are the targets) for
    `cfg.steps` steps. Returns the model (in eval mode) and the loss of every step."""
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, 3])
    f = cfg.downsample
    x_all = _shrink(torch.from_numpy(inputs(frames, preset)), f)
    y_all = torch.from_numpy(frames.semantic[:, f // 2 :: f, f // 2 :: f].astype(np.int64))
    model = SegmentationNet(cfg.width, cfg.levels)
    optimiser = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, cfg.lr, total_steps=cfg.steps, pct_start=cfg.warmup
    )
    loss_fn = nn.CrossEntropyLoss(weight=class_weights(y_all.numpy(), cfg))
    losses = []
    model.train()
    for _ in tqdm(range(cfg.steps), desc="CNN training"):
        x, y = _crops(x_all, y_all, cfg, rng)
        flip = torch.from_numpy(rng.random(cfg.batch) < 0.5)
        x = torch.where(flip[:, None, None, None], x.flip(-1), x)
        y = torch.where(flip[:, None, None], y.flip(-1), y)
        loss = loss_fn(model(x), y)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        losses.append(float(loss.detach()))
    return model.eval(), losses


def _crops(x_all: torch.Tensor, y_all: torch.Tensor, cfg: CnnConfig, rng: np.random.Generator):
    """A batch of random `cfg.crop`-pixel squares of the shrunk frames (whole frames if they
    are no larger)."""
    h, w = x_all.shape[-2:]
    size_y, size_x = min(cfg.crop, h), min(cfg.crop, w)
    index = rng.integers(0, len(x_all), cfg.batch)
    r0 = rng.integers(0, h - size_y + 1, cfg.batch)
    c0 = rng.integers(0, w - size_x + 1, cfg.batch)
    x = torch.stack(
        [x_all[i, :, r : r + size_y, c : c + size_x] for i, r, c in zip(index, r0, c0, strict=True)]
    )
    y = torch.stack(
        [y_all[i, r : r + size_y, c : c + size_x] for i, r, c in zip(index, r0, c0, strict=True)]
    )
    return x, y


@torch.no_grad()
def predict_semantic(
    model: SegmentationNet,
    frames: FrameSet,
    preset: Preset,
    cfg: CnnConfig,
    depth_edge: float = 0.12,
    batch: int = 32,
) -> np.ndarray:
    """(N, H, W) int16 predicted category id + 1 per pixel (0 background), at frame resolution
    (logits upsampled bilinearly). An object whose pixels waver between two look-alikes should
    become one region, not a patchwork of both: with `cfg.region_vote` every depth-connected
    region of object pixels (cut where depth jumps by more than `depth_edge`, relative) takes the
    category of its summed probabilities, else the probabilities are averaged over
    `SMOOTHING`-pixel squares."""
    torch.set_num_threads(1)
    x_all = torch.from_numpy(inputs(frames, preset))
    out = []
    for i in range(0, len(frames), batch):
        x = x_all[i : i + batch]
        probs = _up(model(_shrink(x, cfg.downsample)), x).softmax(1)  # (B, 22, H, W)
        if not cfg.region_vote:
            probs = nn.functional.avg_pool2d(probs, SMOOTHING, 1, SMOOTHING // 2)
        out.append(probs.numpy())
    probs = np.concatenate(out)
    if not cfg.region_vote:
        return probs.argmax(1).astype(np.int16)
    return np.stack([region_vote(probs[i], frames.depth[i], depth_edge) for i in range(len(probs))])


def region_vote(probs: np.ndarray, depth: np.ndarray, edge: float) -> np.ndarray:
    """(H, W) int16 labels from (22, H, W) probabilities: pixels whose most likely class is not
    background, grouped into 4-connected regions cut at relative depth jumps > `edge`; each
    region takes the category with the largest summed probability over its pixels."""
    obj = probs.argmax(0) > 0
    labels, k = ndimage.label(obj & ~depth_edges(depth, edge))
    grown = ndimage.grey_dilation(labels, size=3)  # cut pixels join a neighbouring region
    labels = np.where(obj & (labels == 0), grown, labels)
    if k == 0:
        return np.zeros(depth.shape, np.int16)
    flat = labels.ravel()
    totals = np.stack([np.bincount(flat, p.ravel(), k + 1) for p in probs[1:]], 1)  # (K+1, 21)
    choice = totals.argmax(1) + 1
    return np.where(labels > 0, choice[labels], 0).astype(np.int16)
