"""Kill `python -m clcot_kit reproduce --preset tiny` at random points; every rerun must end
byte-identical to an uninterrupted run (issue 10). `make faults` runs 100 kill points; the CI
test (tests/test_faults.py) runs about 22 of them.

Method:

1. One uninterrupted reference run, with CLCOT_FAULT_LOG set: it counts the fault points each
   stage meets (clcot_kit.core.faults), times each stage, and its files are the expected result
   (sha256 of every file under ROOT/tiny except `.lock`).
2. The kill points are shared out over the stages (every stage gets kills of both signals,
   unless `fixed` pins its kills; the long, resumable stages more) and grouped into trials. A
   trial copies the whole reference run (a real copy: stages append to files in place), deletes
   the folder of its stage S, and runs `reproduce`: only S rebuilds, and the stages after it see
   an identical upstream manifest and are skipped, so one trial costs one stage rather than the
   whole pipeline.
3. A trial kills its run with CLCOT_FAULT=S:n:INT|KILL, n drawn from the points still ahead;
   then kills the rerun again (a chain of up to 3 kills: the later ones hit the resume code);
   then reruns without faults to completion and compares every file, and the set of files (no
   `*.staging`, `*.old`, `.*.tmp` or `parts/` may remain), with the reference.
   With --timed, some kills come from outside instead, after a random fraction of the stage's
   measured time (a Ctrl-C to the process group, or `kill -9` of the main process), because
   injected points only hit the places someone chose.
4. Each run is recorded as killed (exit 130 after SIGINT: the CLI catches KeyboardInterrupt;
   -9 after SIGKILL) or finished (n was beyond the points of that run). Pool workers a SIGKILL
   orphans are killed with the run's process group when the run ends, and counted. A trial that
   fails after clcot_kit/ or data/ changed under the campaign is marked VOID.
5. With `fork` (the pytest test; `make faults` only with --fork) a trial's runs are not started
   as `python -m clcot_kit` but forked from a Forker, a process that has already imported the kit
   and torch, transformers and peft: each run is still a process of its own, in a session of its
   own, killed by real signals, its exit code the CLI's (after its atexit handlers; the
   interpreter's teardown is skipped, which in a fork touches every object: seconds of
   copy-on-write), but it starts in a tenth of a second instead of the ~10 s those imports take
   (most of a skipped stage's cost). The reference run is always a fresh `python -m clcot_kit`,
   so a fork that wrote other bytes than a fresh process would fail every trial.

The random choices come from random.Random(seed): `--seed` reproduces a campaign exactly.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import queue
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from clcot_kit.core.stage import STAGES  # noqa: E402 - after the path, when run as a script

PRESET = "tiny"
ORDER = ("houses", "episodes", "random-agent", "demos", "clean", "annotate", "pretrain", "finetune")
WEIGHTS = {"houses": 1, "episodes": 1, "random-agent": 1, "demos": 3, "clean": 1, "annotate": 3,
           "pretrain": 1, "finetune": 1}  # fmt: skip
"""Share of the kill points beyond the two (one per signal) every stage gets."""
KILLED = {"INT": (130, -signal.SIGINT), "KILL": (-signal.SIGKILL,)}
"""Exit codes of a run that died of the signal (130: the CLI's KeyboardInterrupt handler)."""
TIMEOUT = 900
"""Seconds after which a run counts as hung (tiny `reproduce` takes 30 to 90)."""
CHAIN = 3
"""Kills per trial before its clean rerun (fewer when the stage finishes first)."""
FOLDER_FIELDS = {"variant": "hcot", "dataset": "hd70k", "weighting": "confidence", "history": 4}
"""The option fields of the one stage-1 folder `reproduce --preset tiny` writes."""
LAST_POINT = "swap: staging moved in"
"""After a kill here the stage is complete: nothing is left to kill in a rerun."""


@dataclass
class Run:
    rc: int | None  # None: hung, killed after TIMEOUT
    output: str
    marks: dict[str, float]
    """When each stage printed "<stage>: building" or "resuming" (seconds from the start)."""
    points: list[tuple[str, str]]
    """The fault points the run met: (stage, label), from its CLCOT_FAULT_LOG."""
    seconds: float
    orphans: bool
    """Processes of the run were still alive when its main process ended (then killed)."""


@dataclass
class Kill:
    how: str  # "n=12" (injected at the 12th point) or "t=3.4s" (from outside, after 3.4 s)
    signal: str
    rc: int
    killed: bool
    label: str  # the point it died at (injected kills), or "-"
    orphans: bool  # processes of the run were left alive when it died (pool workers)


@dataclass
class Trial:
    stage: str
    kills: list[Kill] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    """Unexpected exit codes and files not identical to the reference; empty if it passed."""

    def name(self) -> str:
        return f"{self.stage} [{', '.join(f'{k.signal} {k.how}' for k in self.kills)}]"


@dataclass
class Reference:
    root: Path
    files: dict[str, str]
    counts: Counter
    durations: dict[str, float]
    seconds: float
    source: str  # kit_source() when it ran


def run_env() -> dict[str, str]:
    """The environment of every run: this one's, without fault settings, one thread, offline."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CLCOT_FAULT")}
    env.update(OMP_NUM_THREADS="1", HF_HUB_OFFLINE="1", PYTHONHASHSEED="0", PYTHONUNBUFFERED="1")
    return env


def run(
    root: Path, fault: str = "", log: Path | None = None, timed=None, forker: Forker | None = None
) -> Run:
    """`reproduce` into `root`; `timed=(stage, delay, signal)` sends the signal `delay` seconds
    after the stage starts building (if the run has not finished by then). With a `forker`, the
    run is forked from it instead of started as `python -m clcot_kit` (module docstring, 5)."""
    env = run_env()
    if fault:
        env["CLCOT_FAULT"] = fault
    if log:
        env["CLCOT_FAULT_LOG"] = str(log)
    args = ["reproduce", "--preset", PRESET, "--out", str(root)]
    start = time.monotonic()
    if forker:
        proc = forker.popen(args, env)
    else:
        proc = subprocess.Popen(
            [sys.executable, "-m", "clcot_kit", *args], cwd=REPO, env=env, text=True,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
            preexec_fn=_ctrl_c_works,
        )  # fmt: skip
    lines: list[tuple[float, str]] = []
    reader = threading.Thread(target=_read, args=(proc, lines, start))
    reader.start()
    if timed:
        _kill_later(proc, lines, *timed)
    try:
        rc = proc.wait(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:  # a hung run is a failure of its own: rc None
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        rc = None
    seconds = time.monotonic() - start
    orphans = _reap(proc.pid)
    reader.join()
    points = []
    if log and log.exists():
        points = [tuple(line.split("\t", 1)) for line in log.read_text().splitlines()]
    return Run(rc, "".join(line for _, line in lines), _marks(lines), points, seconds, orphans)


def _ctrl_c_works() -> None:
    """In the child: a run started from a background job (`make test &`, some CI runners)
    inherits SIGINT ignored, and Python then raises no KeyboardInterrupt: restore the default."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


FORKER = r"""
import atexit, json, os, signal, sys, traceback
import clcot_kit.__main__ as cli
import clcot_kit.training.stages  # torch, transformers, peft: most of a run's start-up time
print("ready", flush=True)
while line := sys.stdin.readline():
    request = json.loads(line)
    out = os.open(request["out"], os.O_WRONLY)  # the FIFO the driver reads the run's output from
    pid = os.fork()
    if pid == 0:  # the run: `python -m clcot_kit <args>` once its imports are done
        os.setsid()  # a process group of its own, as start_new_session gives a fresh run
        signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C: KeyboardInterrupt
        null = os.open(os.devnull, os.O_RDONLY)
        for fd, to in ((null, 0), (out, 1), (out, 2)):
            os.dup2(fd, to)
        os.close(out)
        os.close(null)
        os.environ.clear()
        os.environ.update(request["env"])
        sys.argv = [cli.__file__, *request["args"]]
        sys.modules["__main__"] = cli  # spawned pool workers import it, as under `python -m`
        try:
            code = cli.main(request["args"])
        except SystemExit as exit:  # argparse
            code = exit.code if isinstance(exit.code, int) else 1
        except KeyboardInterrupt:  # not caught by the CLI: die of SIGINT, as Python does
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGINT)
        except BaseException:
            traceback.print_exc()
            code = 1
        # atexit and flushed output, then no interpreter teardown: in a fork of a big process it
        # touches every object (seconds of copy-on-write); `make faults` exits the usual way
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    os.close(out)
    print("pid", pid, flush=True)
    print("rc", os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]), flush=True)
"""
"""The Forker's program: one run at a time, each forked after the imports (module docstring, 5)."""


class Forker:
    """A `python -c FORKER` process, started once with the runs' environment; `popen` forks a run
    from it. Use as a context manager (it ends when its stdin closes)."""

    def __init__(self) -> None:
        self.folder = Path(tempfile.mkdtemp(prefix="clcot-forker-"))
        self.proc = subprocess.Popen(
            [sys.executable, "-c", FORKER], cwd=REPO, env=run_env(), text=True,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, preexec_fn=_ctrl_c_works,
        )  # fmt: skip
        self.replies: queue.Queue = queue.Queue()
        threading.Thread(target=self._replies, daemon=True).start()
        self.runs = 0
        self.reply("ready", TIMEOUT)

    def _replies(self) -> None:
        for line in self.proc.stdout:
            self.replies.put(line.split())
        self.replies.put(None)  # it died

    def reply(self, word: str, timeout: float | None = None) -> int:
        """The value of the next reply, which must be `word` (RuntimeError if the Forker died)."""
        got = self.replies.get(timeout=timeout)
        if got is None or got[0] != word:
            raise RuntimeError(f"the fault campaign's Forker died (rc {self.proc.poll()})")
        return int(got[1]) if len(got) > 1 else 0

    def popen(self, args: list[str], env: dict[str, str]) -> Forked:
        self.runs += 1
        fifo = self.folder / f"run-{self.runs}.out"
        os.mkfifo(fifo)
        self.proc.stdin.write(json.dumps({"args": args, "env": env, "out": str(fifo)}) + "\n")
        self.proc.stdin.flush()
        stdout = open(fifo)  # noqa: SIM115 - closed by the reader; waits for the Forker's open
        fifo.unlink()
        return Forked(self, self.reply("pid", TIMEOUT), stdout)

    def __enter__(self) -> Forker:
        return self

    def __exit__(self, *exc) -> None:
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        shutil.rmtree(self.folder, ignore_errors=True)


class Forked:
    """A forked run, seen through the part of subprocess.Popen that `run` uses."""

    def __init__(self, forker: Forker, pid: int, stdout) -> None:
        self.forker, self.pid, self.stdout, self.returncode = forker, pid, stdout, None

    def poll(self) -> int | None:
        if self.returncode is None and not self.forker.replies.empty():
            self.returncode = self.forker.reply("rc")
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            try:
                self.returncode = self.forker.reply("rc", timeout)
            except queue.Empty:
                raise subprocess.TimeoutExpired("forked run", timeout) from None
        return self.returncode

    def kill(self) -> None:
        if self.poll() is None:
            os.kill(self.pid, signal.SIGKILL)


def _read(proc: subprocess.Popen, lines: list, start: float) -> None:
    with proc.stdout:
        for line in proc.stdout:  # in a thread: the main one may be waiting to kill
            lines.append((time.monotonic() - start, line))


def _marks(lines: list[tuple[float, str]]) -> dict[str, float]:
    marks = {}
    for t, line in lines:
        for stage in ORDER:
            if f"{stage}: building (" in line or f"{stage}: resuming (" in line:
                marks.setdefault(stage, t)
    return marks


def _kill_later(proc: subprocess.Popen, lines: list, stage: str, delay: float, sig: str) -> None:
    while proc.poll() is None and stage not in _marks(lines):
        time.sleep(0.05)
    time.sleep(delay)
    if proc.poll() is None:  # Ctrl-C reaches the whole group; `kill -9 <pid>` the main process
        if sig == "INT":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.kill()


def _reap(pgid: int) -> bool:
    """Kill what is left of the run's process group (pool workers of a SIGKILLed run); True if
    anything was."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        return False
    return True


def snapshot(run_root: Path) -> dict[str, str]:
    """{path under ROOT/tiny: sha256} of every file but the lock."""
    tiny = run_root / PRESET
    return {
        p.relative_to(tiny).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(tiny.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


def kit_source() -> str:
    """A hash of the kit's code and data: trials after they change compare other outputs."""
    h = hashlib.sha256()
    for p in sorted([*(REPO / "clcot_kit").rglob("*.py"), *(REPO / "data").rglob("*")]):
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def differences(expected: dict[str, str], got: dict[str, str]) -> list[str]:
    """The files that differ from the reference: changed, missing or left over."""
    out = [f"changed: {f}" for f in expected if f in got and got[f] != expected[f]]
    out += [f"missing: {f}" for f in expected if f not in got]
    return out + [f"left over: {f}" for f in got if f not in expected]


def reference(work: Path) -> Reference:
    root, log = work / "reference", work / "reference.log"
    source, r = kit_source(), run(root, log=log)
    if r.rc != 0:
        raise RuntimeError(f"the uninterrupted reference run failed ({r.rc}):\n{r.output[-3000:]}")
    starts = sorted(r.marks.items(), key=lambda item: item[1])
    ends = [t for _, t in starts[1:]] + [r.seconds]
    durations = {stage: end - t for (stage, t), end in zip(starts, ends, strict=True)}
    counts = Counter(stage for stage, _ in r.points)
    return Reference(root, snapshot(root), counts, durations, r.seconds, source)


def plan(
    points: int,
    timed: float,
    rng: random.Random,
    weights: dict = WEIGHTS,
    fixed: dict | None = None,
) -> list:
    """[(stage, [(signal, timed?), ...])]: the kill points per stage, signals alternating. A stage
    in `fixed` ({stage: ("INT", ...)}) gets exactly those kills, and no share of the rest."""
    fixed = fixed or {}
    free = [s for s in ORDER if s not in fixed]
    pinned = sum(len(sigs) for sigs in fixed.values())
    total = max(points, 2 * len(free) + pinned)
    share = {s: (total - 2 * len(free) - pinned) * weights[s] / sum(weights[f] for f in free)
             for s in free}  # fmt: skip
    counts = {s: 2 + int(share[s]) for s in free}
    for s in sorted(free, key=lambda s: share[s] - int(share[s]), reverse=True):
        if sum(counts.values()) + pinned < total:
            counts[s] += 1
    sigs = {s: [("INT", "KILL")[i % 2] for i in range(counts[s])] for s in free}
    sigs.update({s: list(v) for s, v in fixed.items()})
    return [(s, [(g, rng.random() < timed) for g in sigs[s]]) for s in ORDER]


def run_trial(
    ref: Reference, stage: str, kills: list, rng: random.Random, work: Path,
    forker: Forker | None = None,
) -> Trial:  # fmt: skip
    """One chain of kills of `stage` (see the module docstring), then a clean rerun and the
    comparison; every run forked from `forker` if given. Stops the chain early when nothing is
    left to kill (the unused kills are `kills[len(trial.kills):]`)."""
    trial, root = Trial(stage), work / "trial"
    shutil.rmtree(root, ignore_errors=True)
    shutil.copytree(ref.root, root, symlinks=True)
    folder = root / PRESET / STAGES[stage].folder.format(**FOLDER_FIELDS)
    shutil.rmtree(folder)
    ahead = ref.counts[stage]
    for i, (sig, timed) in enumerate(kills):
        log = work / f"trial-{i}.log"
        log.unlink(missing_ok=True)
        if timed:
            delay = rng.uniform(0.0, ref.durations[stage])
            r, how = run(root, log=log, timed=(stage, delay, sig), forker=forker), f"t={delay:.1f}s"
        else:
            n = rng.randint(1, max(1, ahead))
            r, how = run(root, f"{stage}:{n}:{sig}", log, forker=forker), f"n={n}"
        killed, met = r.rc in KILLED[sig], [label for s, label in r.points if s == stage]
        label = met[-1] if killed and met and not timed else "-"
        trial.kills.append(Kill(how, sig, r.rc, killed, label, r.orphans))
        if r.rc != 0 and not killed:
            trial.problems.append(f"run {i + 1} exited {r.rc}: {_tail(r.output)}")
            return trial
        if STAGES[stage].resumable:
            ahead = max(1, ahead - len(met) + 1)
        if not killed or label == LAST_POINT:
            break
    final = run(root, forker=forker)
    if final.rc != 0:
        trial.problems.append(f"the final rerun exited {final.rc}: {_tail(final.output)}")
    trial.problems += differences(ref.files, snapshot(root))
    if trial.problems and kit_source() != ref.source:
        trial.problems.insert(0, "VOID: clcot_kit/ or data/ changed since the reference run")
    if trial.problems:  # kept for a look
        shutil.copytree(root, work / f"failed-{stage}-{len(list(work.glob('failed-*')))}")
    return trial


def _tail(output: str, lines: int = 12) -> str:
    return "\n    ".join(["", *output.rstrip().splitlines()[-lines:]])


def campaign(
    points: int, seed: int, timed: float, work: Path, weights: dict = WEIGHTS,
    fixed: dict | None = None, fork: bool = False, ref: Reference | None = None,
):  # fmt: skip
    """Run the whole test in `work`; returns (reference, trials). `weights`, `fixed`: see `plan`.
    With `fork`, the trials' runs are forked from a Forker (module docstring, 5); `ref`: a
    reference run made before (by `reference`, unchanged since), else one is made in `work`."""
    rng = random.Random(seed)
    ref = ref or reference(Path(work))
    trials = []
    with Forker() if fork else contextlib.nullcontext() as forker:
        for stage, kills in plan(points, timed, rng, weights, fixed):
            while kills:
                start = time.monotonic()
                trial = run_trial(ref, stage, kills[:CHAIN], rng, work, forker)
                trials.append(trial)
                seconds, ok = time.monotonic() - start, "ok  " if not trial.problems else "FAIL"
                print(f"  {ok} {trial.name()} ({seconds:.0f} s)", flush=True)
                kills = kills[len(trial.kills) :]
    return ref, trials


def summary(ref: Reference, trials: list[Trial]) -> str:
    """The table `make faults` prints: per stage, kill points tried and killed, per signal."""
    kills = [(t.stage, k) for t in trials for k in t.kills]
    head = ("stage", "points", "tried", "killed", "INT", "KILL", "timed", "trials", "identical")
    rows = ["{:13} {:>6} {:>5} {:>6} {:>7} {:>7} {:>5} {:>6} {:>9}".format(*head)]
    for stage in ORDER:
        ks = [k for s, k in kills if s == stage]
        ts = [t for t in trials if t.stage == stage]
        per = [f"{sum(k.killed for k in ks if k.signal == g)}/{sum(k.signal == g for k in ks)}"
               for g in KILLED]  # fmt: skip
        timed = sum(k.how.startswith("t=") for k in ks)
        cells = (stage, ref.counts[stage], len(ks), sum(k.killed for k in ks), *per, timed,
                 len(ts), sum(not t.problems for t in ts))  # fmt: skip
        rows.append("{:13} {:>6} {:>5} {:>6} {:>7} {:>7} {:>5} {:>6} {:>9}".format(*cells))
    labels = Counter(k.label.split(" (")[0] for _, k in kills if k.killed and k.label != "-")
    rows.append("killed at (injected): " + ", ".join(f"{k} x{n}" for k, n in labels.items()))
    total, good = sum(k.killed for _, k in kills), sum(not t.problems for t in trials)
    rows.append(
        f"kill points tried {len(kills)}, really killed {total} (the rest finished first); "
        f"byte-identical reruns {good} of {len(trials)} trials"
    )
    orphans = {g: sum(k.orphans for _, k in kills if k.signal == g) for g in KILLED}
    rows.append(f"runs that left processes behind, killed then: {orphans}")
    for t in trials:
        if t.problems:
            rows.append(f"FAILED: {t.name()}: " + "; ".join(t.problems[:10]))
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=100, help="kill points (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random choices")
    parser.add_argument("--timed", type=float, default=0.2, help="share of kills from outside")
    parser.add_argument("--work", type=Path, help="work folder (default: temp, deleted if passed)")
    parser.add_argument(
        "--fork", action="store_true",
        help="fork the trials' runs from one process that imported the kit (faster; the default "
        "starts each as python -m clcot_kit, as a user does)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    start = time.monotonic()
    work = Path(args.work or tempfile.mkdtemp(prefix="clcot-faults-"))
    print(f"fault injection: {args.points} kill points, seed {args.seed}, in {work}", flush=True)
    ref, trials = campaign(args.points, args.seed, args.timed, work, fork=args.fork)
    print(summary(ref, trials))
    print(f"[reference run {ref.seconds:.0f} s; {time.monotonic() - start:.0f} s in all]")
    failed = any(t.problems for t in trials)
    if failed:
        print(f"failed trials' folders kept in {work}/failed-*")
    elif not args.work:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
