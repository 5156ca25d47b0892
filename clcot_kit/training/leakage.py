"""The zero-shot guarantee: no held-out (C05) category is ever a navigation target in stage 1.

Table IV's novel-object split trains on HD-35k-C16 and tests on the five categories held out of
it (layout.UNSEEN_CATEGORIES). Stage 0 may mention them (a real VLM knows what a bed is), but a
stage-1 dataset whose spec keeps only the seen categories must not make one a target: not as the
sample's `target` field, and not in the first question's "searching a house for a <target>".
The finetune stage calls `check_stage1_targets` before it trains, and refuses with the first
offending sample named; tests/test_leakage.py checks the real files.
"""

from __future__ import annotations

import re

from clcot_kit.core import datasets as spec
from clcot_kit.core import layout
from clcot_kit.hcot.qa import Sample

_TARGET_IN_QUESTION = re.compile(r"searching a house for an? (\w+)")


def question_target(sample: Sample) -> str | None:
    """The target the first question names, if it names one."""
    found = _TARGET_IN_QUESTION.search(sample.conversation[0]["value"])
    return found.group(1) if found else None


def leaked_samples(samples: list[Sample]) -> list[tuple[str, str]]:
    """(sample id, category) of every sample whose target or question names an unseen one."""
    unseen = set(layout.UNSEEN_CATEGORIES)
    leaks = []
    for s in samples:
        named = {s.target, question_target(s)} & unseen
        leaks += [(s.sample_id, c) for c in sorted(named)]
    return leaks


def check_stage1_targets(samples: list[Sample], dataset: str) -> None:
    """ValueError naming the first leak when `dataset` keeps only the seen categories."""
    if spec.dataset(dataset).categories != "seen":
        return
    leaks = leaked_samples(samples)
    if leaks:
        sample_id, category = leaks[0]
        raise ValueError(
            f"dataset {dataset!r} keeps only the seen categories, but sample {sample_id} has the "
            f"held-out category {category!r} as its target ({len(leaks)} such samples); the "
            f"novel-object split would not be zero-shot. Held out: "
            f"{', '.join(layout.UNSEEN_CATEGORIES)}"
        )
