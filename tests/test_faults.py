"""Issue 10: `reproduce --preset tiny` killed by SIGINT and SIGKILL at 22 random fault points,
spread over every stage, and rerun: every final file must be byte-identical to an uninterrupted
run's, with no staging, `.old` or temporary file left over. The method is in tests/faults.py;
`make faults` runs the same test with 100 kill points and kills sent by the clock from outside.
"""

from __future__ import annotations

from collections import Counter

import faults  # tests/faults.py: pytest puts tests/ on sys.path

POINTS = 22
SEED = 10
WEIGHTS = {"houses": 1, "episodes": 1, "random-agent": 1, "demos": 0, "clean": 1, "annotate": 5,
           "pretrain": 0, "finetune": 0}  # fmt: skip
"""How the kill points beyond two per stage are shared: 3 per short stage, 8 for annotate, only
the two (one chain) for demos, whose trial costs a whole collection and a process pool per run
(make faults gives it a quarter of its 100), and for the two training stages (a trial retrains)."""


def test_reproduce_killed_anywhere_reruns_to_identical_files(tmp_path):
    ref, trials = faults.campaign(POINTS, SEED, timed=0.0, work=tmp_path, weights=WEIGHTS)
    report = faults.summary(ref, trials)

    assert set(ref.counts) == set(faults.ORDER), f"stages without fault points:\n{report}"
    failed = "\n".join(f"{t.name()}: {'; '.join(t.problems[:5])}" for t in trials if t.problems)
    assert not failed, f"reruns that failed or differ from the uninterrupted run:\n{failed}"

    killed = Counter((stage, k.signal) for stage, k in _kills(trials) if k.killed)
    missing = [(s, g) for s in faults.ORDER for g in ("INT", "KILL") if not killed[s, g]]
    assert not missing, f"(stage, signal) never killed: {missing}\n{report}"
    assert sum(killed.values()) >= 20, report


def _kills(trials):
    return [(t.stage, k) for t in trials for k in t.kills]
