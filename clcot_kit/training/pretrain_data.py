"""Stage 0's corpus: what a VLM knows before it ever navigates (paper §IV-B's base model).

A real VLM comes to fine-tuning able to name what it sees and knowing where things usually are
(towels in bathrooms). Zero-shot transfer to novel targets rests on that (Table IV). The kit's
model starts from random weights, so stage 0 teaches both, with no navigation in it:

- **captions** of egocentric frames of the training houses (perception.sample_frames: most face
  an object): which objects, on which side, how far, in the words of the P1 answers
  (sentences.objects_text over the renderer's truth);
- **commonsense QA** about all 21 categories and every room type, from a knowledge source
  (hcot.knowledge): how likely a category is in a room type, where a category is usually found,
  what a room type usually holds. Text only, no image. It covers the five targets held out of
  HD-35k-C16 too, since a real VLM knows them; stage 1 must never make them navigation targets
  (clcot_kit.training.leakage checks).

A conversation here has the shape of a QA sample's ({"from", "value"} turns, `<image>` in the
first question when there is an image) and no action answer.
"""

from __future__ import annotations

import numpy as np

from clcot_kit.core import layout
from clcot_kit.core.config import Preset
from clcot_kit.hcot import prompts as pr
from clcot_kit.hcot.detector import Detection
from clcot_kit.hcot.knowledge import KnowledgeSource
from clcot_kit.hcot.sentences import objects_text
from clcot_kit.sim.perception import FrameSet, PerceptionStudyConfig, sample_frames

CAPTION_QUESTION = "<image>\nWhich objects do you see, and how are they arranged?"
MIN_CAPTION_AREA = 0.002
"""Objects covering less of the frame are not named (the perception study's threshold)."""
MAX_CAPTION_OBJECTS = 4


def caption_frames(preset: Preset, n: int, seed: int) -> FrameSet:
    """`n` frames of the training houses with their truth (never the validation houses)."""
    return sample_frames(preset, "train", n, PerceptionStudyConfig(seed=seed))


def frame_detections(frames: FrameSet, i: int) -> list[Detection]:
    """The true objects of frame i as detections: largest first, side from the centroid's
    image third, distance the median depth over the object's pixels."""
    inst, depth = frames.instance[i], frames.depth[i]
    lut = frames.instance_category[i]
    width = inst.shape[1]
    found = []
    for box in np.unique(inst[inst > 0]):
        if lut[box] == 0:
            continue
        mask = inst == box
        area = float(mask.mean())
        if area < MIN_CAPTION_AREA:
            continue
        col = float(np.nonzero(mask)[1].mean()) / width
        side = "left" if col < 1 / 3 else "right" if col > 2 / 3 else "center"
        distance = round(float(np.median(depth[mask])), 1)
        name = layout.CATEGORIES[int(lut[box]) - 1].name
        found.append(Detection(name, side, distance, round(area, 4), 1.0, int(box) - 1, name, side))
    found.sort(key=lambda d: (-d.area, d.box_id))
    return found[:MAX_CAPTION_OBJECTS]


def caption_conversation(detections: list[Detection]) -> list[dict]:
    answer = f"I see {objects_text(detections, pr.load_phrases())}."
    return [{"from": "human", "value": CAPTION_QUESTION}, {"from": "gpt", "value": answer}]


def commonsense_conversations(source: KnowledgeSource) -> list[list[dict]]:
    """One question per (category, room type), one per category, one per room type."""
    phrases = pr.load_phrases()
    rooms, cats = list(layout.ROOM_TYPES), list(layout.CATEGORIES)
    table = np.array([[source.target_in_room(c, r) for r in rooms] for c in cats])  # (C, R)
    out = []
    for ci, cat in enumerate(cats):
        for ri, room in enumerate(rooms):
            p = table[ci, ri]
            kind = "yes" if p >= 0.5 * table[ci].max() and p > 0 else "no"
            answer = phrases[("plausible", kind)].format(room=room, target=cat, p=f"{p:.2f}")
            out.append(_qa(f"Is a {room} a plausible place to find a {cat}?", answer + "."))
        best = np.argsort(-table[ci], kind="stable")[:2]
        places = " or a ".join(f"{rooms[r]} (probability {table[ci, r]:.2f})" for r in best)
        out.append(_qa(f"Where is a {cat} usually found?", f"in a {places}."))
    for ri, room in enumerate(rooms):
        top = np.argsort(-table[:, ri], kind="stable")[:4]
        items = ", ".join(cats[c] for c in top if table[c, ri] > 0) or "nothing in particular"
        out.append(_qa(f"Which objects are usually in a {room}?", f"{items}."))
    return out


def _qa(question: str, answer: str) -> list[dict]:
    return [{"from": "human", "value": question}, {"from": "gpt", "value": answer}]
