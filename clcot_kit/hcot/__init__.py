"""H-CoT annotation and closed-loop confidence: cleaned demonstrations -> QA datasets.

Notebooks 03 (the generator) and 04 (confidence). Paper: §III-C (perception rounds P1-P3,
planning rounds L1-L3), §III-D (confidence c and the weight w = 1 / (1 + exp(-α (c - β)))),
§IV-B (which pretrained model answered which round), Table V's rows (pure text, standard CoT,
H-CoT: the prompt variants).

Public names: `prompts` (the templates in `data/prompts/*.toml`, discovered: a new file is a new
variant; parsers), `answerers` (the registries of answerers per round kind: perception P1,
knowledge P2/P3/L1, planning L2), `detector` (the simulated VLM detector), `knowledge` and
`knowledge_embedding` (co-occurrence, the generator's prior, all-MiniLM-L6-v2), `planner` (L2),
`free_text` (reading a model's free-text answers back),
`confidence`, `annotate` (the hidden pass at one step, graded against the simulator's truth),
`qa` (the sample record, files, InternVL export), `datasets` (the `annotate` stage), `evaluate`
and `plots` (error rates, AUROC, reliability). `hf_backend` (a local transformers model as an
answerer) loads torch, so it is imported only when a round asks for it.

Data flow: `demos/clean/*.jsonl` -> `datasets.run_annotation` re-renders each kept step ->
`annotate.Annotator` asks each round's registered answerer, grades every answer -> `confidence`
aligns the parsed suggestion with the human's action -> one `qa.Sample` per step and variant in
`qa/<variant>/samples.jsonl`, frames in `qa/images/`, an InternVL export beside them.
"""

from __future__ import annotations

from clcot_kit.hcot import (
    annotate,
    answerers,
    confidence,
    datasets,
    detector,
    evaluate,
    free_text,
    knowledge,
    planner,
    plots,
    prompts,
    qa,
)

__all__ = [
    "annotate",
    "answerers",
    "confidence",
    "datasets",
    "detector",
    "evaluate",
    "free_text",
    "knowledge",
    "planner",
    "plots",
    "prompts",
    "qa",
]
