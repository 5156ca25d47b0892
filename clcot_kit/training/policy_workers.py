"""Closed-loop play in several processes, each with its own copy of the policy (issue 12 §5).

On this CPU the multi-turn policy is bound by many small operations (each decode step of the
chain is a few dozen of them), which split poorly across torch threads. A second process with its
own batch gained 1.68-2.11x at batch 64, a second thread 1.55-1.67x (benchmarks/training_speed.py
measures both), and each process also steps its own environments.

`play` splits the episodes into interleaved shares (episode i to worker i mod n, so each worker
sees every house), plays each share in a spawned process with `sim.agents.run_lockstep`, and
puts the trajectories back in episode order. Each episode's actions are those one process
gives: the policy acts on each row alone (tests/test_policy.py).

A worker rebuilds the policy from its weights, tokenizer and settings (ChainPolicy.__reduce__),
sets torch to one thread, and reports each finished episode on a queue, which the parent's
progress bar reads.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

import torch
from tqdm.auto import tqdm

from clcot_kit.sim.agents import run_lockstep

_WORKER: dict = {}  # in a worker process: its policy, slot class, env factory, progress queue


def play(
    make_env: Callable, policy, slots: type, episodes: list, batch_size: int, keep_chains: int,
    progress: bool, workers: int,
) -> tuple[list, list]:  # fmt: skip
    """`policy.run_batched`'s result (trajectories in episode order, the decisions of the first
    `keep_chains` episodes) from `workers` processes; the policy's counts gain theirs. `slots`
    is the slot interface around the policy (policy.ChainSlots: given, not imported, so the two
    modules do not import each other)."""
    context = mp.get_context("spawn")
    reports = context.Queue()
    shares = [list(range(w, len(episodes), workers)) for w in range(workers)]
    jobs = [([episodes[i] for i in share], batch_size, _kept(share, keep_chains))
            for share in shares]  # fmt: skip
    # an executor, not a Pool: a worker that dies raises BrokenProcessPool instead of hanging
    with ProcessPoolExecutor(workers, context, _start, (policy, slots, make_env, reports)) as pool:
        pending = [pool.submit(_play_share, *job) for job in jobs]
        with tqdm(total=len(episodes), desc="policy", disable=not progress) as bar:
            while not all(p.done() for p in pending):
                if done := _drain(reports, timeout=0.2):  # update(0) would redraw the bar
                    bar.update(done)
            bar.update(_drain(reports, timeout=0))
        results = [p.result() for p in pending]  # a worker's exception is raised here
    trajectories: list = [None] * len(episodes)
    chains: dict[int, list] = {}
    for share, (played, kept, counts) in zip(shares, results, strict=True):
        for local, index in enumerate(share):
            trajectories[index] = played[local]
            if local in kept:
                chains[index] = kept[local]
        policy.counts.update(counts)
    return trajectories, [chains[i] for i in range(min(keep_chains, len(episodes)))]


def _kept(share: list[int], keep_chains: int) -> int:
    """How many of a share's first episodes are among the first `keep_chains` overall."""
    return sum(1 for index in share if index < keep_chains)


def _drain(reports, timeout: float) -> int:
    """Episodes reported finished since the last call (waiting up to `timeout` for the first)."""
    done = 0
    try:
        reports.get(timeout=timeout) if timeout else reports.get_nowait()
        done += 1
        while True:
            reports.get_nowait()
            done += 1
    except queue.Empty:
        return done


def _start(policy, slots: type, make_env: Callable, reports) -> None:
    torch.set_num_threads(1)  # n workers on n cores: more threads would fight (NOTES.md)
    _WORKER.update(policy=policy, slots=slots, make_env=make_env, reports=reports)


def _play_share(episodes: list, batch_size: int, keep: int) -> tuple[list, dict, dict]:
    policy, reports = _WORKER["policy"], _WORKER["reports"]
    policy.counts.clear()
    slots = _WORKER["slots"](policy, keep)
    trajectories = run_lockstep(_WORKER["make_env"], slots, episodes, batch_size, progress=False,
                                ended=lambda _: reports.put(1))  # fmt: skip
    return trajectories, slots.chains, dict(policy.counts)
