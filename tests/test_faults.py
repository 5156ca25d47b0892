"""Issue 10: `reproduce --preset tiny` killed by SIGINT and SIGKILL at 22 random fault points,
spread over every stage, and rerun: every final file must be byte-identical to an uninterrupted
run's, with no staging, `.old` or temporary file left over. The method is in tests/faults.py.

Which kills run where:

- here (`make test`): every data stage (houses to annotate) is killed with both signals, and each
  training stage once, pretrain by SIGINT and finetune by SIGKILL: a trial of a training stage
  retrains it per run (its fault points all come after training, and the checkpoints are gone
  by then), and both stages share the stage runner and Trainer code those kills test. The
  reference is the session's uninterrupted run (conftest.py `tiny_reference`, a fresh
  `python -m clcot_kit`); the trials' runs are forked from a process that has imported the kit
  once (tests/faults.py, method step 5): real processes and signals without the ~10 s of imports
  per run, which were most of this test's time.
- `make faults`: 100 kill points, every stage with both signals (the training stages 9 each, in
  chains of 3, so later kills hit reruns that resume a killed one), a fifth of them sent by the
  clock from outside (the only kills that can land inside a training loop), every run a fresh
  `python -m clcot_kit` process.
"""

from __future__ import annotations

from collections import Counter

import faults  # tests/faults.py: pytest puts tests/ on sys.path

POINTS = 22
SEED = 10
WEIGHTS = {"houses": 1, "episodes": 1, "random-agent": 1, "demos": 0, "clean": 1, "annotate": 5,
           "pretrain": 0, "finetune": 0}  # fmt: skip
"""How the kill points beyond two per data stage are shared: 3 per short stage, 6 for annotate,
only the two (one chain) for demos, whose every run starts a process pool per file (make faults
gives it a quarter of its 100)."""
TRAINING = {"pretrain": ("INT",), "finetune": ("KILL",)}
"""The training stages' kills here: one each, one signal each (the module docstring says why)."""


def test_reproduce_killed_anywhere_reruns_to_identical_files(tiny_reference, tmp_path):
    ref, trials = faults.campaign(POINTS, SEED, timed=0.0, work=tmp_path, weights=WEIGHTS,
                                  fixed=TRAINING, fork=True, ref=tiny_reference)  # fmt: skip
    report = faults.summary(ref, trials)

    assert set(ref.counts) == set(faults.ORDER), f"stages without fault points:\n{report}"
    failed = "\n".join(f"{t.name()}: {'; '.join(t.problems[:5])}" for t in trials if t.problems)
    assert not failed, f"reruns that failed or differ from the uninterrupted run:\n{failed}"

    killed = Counter((stage, k.signal) for stage, k in _kills(trials) if k.killed)
    wanted = {s: TRAINING.get(s, ("INT", "KILL")) for s in faults.ORDER}
    missing = [(s, g) for s, sigs in wanted.items() for g in sigs if not killed[s, g]]
    assert not missing, f"(stage, signal) never killed: {missing}\n{report}"
    assert sum(killed.values()) >= 20, report


def _kills(trials):
    return [(t.stage, k) for t in trials for k in t.kills]
