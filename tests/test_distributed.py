"""The kit's training under torchrun: two CPU processes (DDP over gloo) with batch B each give the
gradients, losses and weights of one process with batch 2B (issue 12 §6).

Both runs are `python -m clcot_kit.training.distributed_check` (its docstring says why they see
the same global batch), started side by side to save wall time; the test compares the files they
write. Tolerances: float32 has a relative rounding of 6e-8; the two runs sum the same terms in
another order (two half-batch means averaged by the all-reduce against one mean, and halves padded
to other lengths change the matmul shapes), so gradients agree to a few ulps of their size:
atol 1e-6 and rtol 1e-4 against a largest gradient of ~0.35 and a measured largest difference of
~7e-8. Parameters after 3 AdamW steps at lr 1e-3 are compared with atol 1e-5: Adam divides each
gradient by its own running magnitude, so a near-zero gradient component's rounding can move its
update by a visible fraction of lr (measured: 1.3e-6), while a wrong batch or a missed all-reduce
moves most weights by ~lr = 1e-3, as the step-to-step check below shows for gradients.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

BATCH, STEPS = 2, 3
"""Per-process batch and optimizer steps: enough for step 2 and 3 to start from updated weights
(so the ranks' parameters must stay in sync), few enough that process start-up dominates."""
TIMEOUT = 150
"""Seconds per run: importing torch + transformers takes ~10-30 s on 2 shared cores."""
TORCHRUN = shutil.which("torchrun", path=str(Path(sys.executable).parent)) or shutil.which(
    "torchrun"
)

pytestmark = [
    pytest.mark.skipif(TORCHRUN is None, reason="torchrun is not installed"),
    pytest.mark.skipif(
        not (torch.distributed.is_available() and torch.distributed.is_gloo_available()),
        reason="this torch has no gloo backend",
    ),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


LAUNCHER_VARIABLES = ("RANK", "LOCAL_RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT")
"""Dropped from the environment: a test run inside a launcher must not make the single run join."""


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in LAUNCHER_VARIABLES}
    env.update(OMP_NUM_THREADS="1", HF_HUB_OFFLINE="1", PYTHONHASHSEED="0")
    return env


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("distributed")
    module = ["-m", "clcot_kit.training.distributed_check", "--steps", str(STEPS)]
    commands = {
        "two": [TORCHRUN, "--nnodes", "1", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
                "--master_port", str(_free_port()), *module, "--out", str(root / "two"),
                "--batch", str(BATCH)],
        "one": [sys.executable, *module, "--out", str(root / "one"), "--batch", str(2 * BATCH)],
    }  # fmt: skip
    procs = {
        name: subprocess.Popen(
            cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        for name, cmd in commands.items()
    }
    for name, proc in procs.items():
        try:
            output, _ = proc.communicate(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            for p in procs.values():
                p.kill()
            pytest.fail(f"the {name!r} run took over {TIMEOUT} s")
        assert proc.returncode == 0, f"{' '.join(commands[name])} failed:\n{output[-3000:]}"
    return {name: root / name for name in commands}


def _load(folder: Path, name: str) -> dict[str, torch.Tensor]:
    return load_file(str(folder / f"{name}.safetensors"))


def test_the_two_ranks_together_read_the_single_process_batch(runs):
    one = json.loads((runs["one"] / "log.json").read_text())
    two = json.loads((runs["two"] / "log.json").read_text())
    assert (one["world"], two["world"], one["steps"], two["steps"]) == (1, 2, STEPS, STEPS)
    rank0, rank1 = two["read"]
    for step in range(STEPS):
        assert not set(rank0[step]) & set(rank1[step])  # each example on one rank only
        assert sorted(rank0[step] + rank1[step]) == sorted(one["read"][0][step])
    assert two["loss"] == pytest.approx(one["loss"], rel=1e-5)  # Trainer gathers the ranks' loss


def test_the_gradients_and_weights_agree_with_one_process(runs):
    g1, g2 = _load(runs["one"], "grads"), _load(runs["two"], "grads")
    assert g1.keys() == g2.keys() and len(g1) > STEPS
    assert {k.split("/")[0] for k in g1} == {f"step{s + 1}" for s in range(STEPS)}
    worst = max(float((g1[k] - g2[k]).abs().max()) for k in g1)
    assert all(torch.allclose(g1[k], g2[k], rtol=1e-4, atol=1e-6) for k in g1), worst
    p1, p2 = _load(runs["one"], "params"), _load(runs["two"], "params")
    assert p1.keys() == p2.keys()
    assert all(torch.allclose(p1[k], p2[k], rtol=0, atol=1e-5) for k in p1)


def test_the_tolerance_tells_batches_apart(runs):
    """Another batch (step 2 against step 1) misses the tolerance by orders of magnitude, so
    agreement above is not an artefact of a loose bound."""
    g = _load(runs["one"], "grads")
    names = [k.removeprefix("step1/") for k in g if k.startswith("step1/")]
    gap = max(float((g[f"step1/{n}"] - g[f"step2/{n}"]).abs().max()) for n in names)
    assert gap > 1e-3
