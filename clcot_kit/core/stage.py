"""The one stage mechanism: every stage of the pipeline runs through `run_stage`.

A stage (`houses`, `episodes`, `random-agent`, `demos`, `clean`, `annotate`, `export`, `pretrain`,
`finetune`, and the coming evaluation stages) writes one folder under `runs/<preset>/`. `run_stage`:

1. **locks** the run folder (clcot_kit.core.lock): a second run refuses at once, naming the pid;
2. **finishes or undoes a swap** a killed run left half done;
3. **checks its upstream**: every stage it reads must be complete, current and intact (checksums),
   or it refuses, naming the problem and the command that fixes it;
4. **fingerprints its inputs** (the preset fields it uses, the `data/` files it reads, the
   upstream manifests' hashes, its schema, its options) and compares them with its manifest
   (clcot_kit.core.manifest): current and intact -> skipped, in one line; otherwise rebuilt,
   saying why;
5. **builds into a staging folder** (`<folder>.staging/`) and swaps it in whole only when complete:
   a failed or killed stage leaves the previous complete output, or none. A resumable stage
   (`demos`, `annotate`, `pretrain`, `finetune`) keeps its staging folder when interrupted and
   resumes it, if its inputs are the same; with other inputs it refuses, naming what changed,
   unless `force`.

Why not DVC or doit: see the README ("Why the kit has its own stage runner").
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from tqdm.auto import tqdm

from clcot_kit.core import faults, lock
from clcot_kit.core.layout import DATA_DIR
from clcot_kit.core.manifest import (
    MANIFEST,
    Manifest,
    checksums,
    describe_changes,
    file_sha256,
    manifest_hash,
    preset_values,
    remove_temp_files,
    verify,
)
from clcot_kit.core.runs import RUNS_DIR, stage_command

SIM = ("house", "agent", "camera", "nav", "task", "splits")
"""The preset sections every simulated stage depends on (the houses and the embodiment)."""
WORLD_DATA = ("categories.csv", "rooms.csv", "room_object_prior.csv", "room_adjacency.csv")
"""The data/ files the house generator and the world read."""
ANNOTATE_DATA = (*WORLD_DATA, "detector_confusions.csv", "prompts/*.toml")
WORLD_VERSION = 2
"""Version of the simulated world, recorded by every stage that reads the houses: bump it when the
same preset and data/ give other houses or other frames (a new look in the renderer, a new rule in
the generator), so `reproduce` rebuilds every stage on the new world. 2: issue 11's world
(look-alike categories, per-instance colours, lighting, patterns; houses where priors pay)."""


@dataclass(frozen=True)
class StageSpec:
    """One row of the stage table: what a stage writes, reads and depends on."""

    name: str
    """The command name (`python -m clcot_kit <name>`)."""
    folder: str
    """Its output folder inside the run folder (`{param}` fields filled from the options)."""
    upstream: tuple[str, ...]
    """The stages whose outputs it reads (their manifests' hashes are among its inputs)."""
    sections: tuple[str, ...]
    """The preset sections it uses (with the preset's name and seed)."""
    data: tuple[str, ...]
    """The data/ files it reads (globs relative to data/)."""
    verb: str
    """How messages say it ran: "demos were collected"."""
    schema: int = 1
    """Its output format version: bump it when its files change shape, so old outputs rebuild."""
    resumable: bool = False
    """Keeps an interrupted staging folder and resumes it (long stages)."""
    repairable: bool = False
    """A finished output with damaged files is reopened and only the damage redone (its build
    checks every item it resumes); otherwise it is rebuilt."""
    unit: str = "items done"
    """What a progress message counts: "val: 6 of 10 demos collected"."""
    subset_options: tuple[str, ...] = ()
    """Options (lists) for which an output made with more values also serves fewer: `annotate
    --variant hcot` after `reproduce` wrote all three variants is current, not a rebuild."""


STAGES: dict[str, StageSpec] = {s.name: s for s in (
    StageSpec("houses", "houses", (), SIM, WORLD_DATA, "houses were built"),
    StageSpec("episodes", "episodes", (), SIM, WORLD_DATA, "episodes were sampled"),
    StageSpec("random-agent", "sim", ("episodes",), SIM, WORLD_DATA,
              "the random agent was evaluated"),
    StageSpec("demos", "demos/raw", (), (*SIM, "searcher", "demos"), WORLD_DATA,
              "demos were collected", schema=2, resumable=True, repairable=True,
              unit="demos collected"),
    StageSpec("clean", "demos/clean", ("demos",), (*SIM, "searcher", "demos", "cleaning"),
              WORLD_DATA, "demos were cleaned", schema=2),
    StageSpec("annotate", "qa", ("clean",),
              (*SIM, "cleaning", "detector", "knowledge", "planner", "confidence", "annotate"),
              ANNOTATE_DATA, "the demos were annotated", schema=2, resumable=True,
              unit="demos annotated", subset_options=("variants",)),
    StageSpec("export", "exports/{variant}-{dataset}", ("annotate",), ("annotate",), (),
              "the dataset was exported"),
    # the vocabulary of stage 0's tokenizer covers the QA variants' words: annotate is upstream
    StageSpec("pretrain", "models/base", ("annotate",), (*SIM, "vlm", "pretrain"),
              (*WORLD_DATA, "prompts/*.toml"), "the base model was pretrained", resumable=True),
    # the base model (stage 0's manifest, or a local checkpoint) is in the options (`base`)
    StageSpec("finetune", "models/{variant}-{dataset}-{weighting}-h{history}",
              ("annotate", "clean"), ("vlm", "finetune", "confidence"), ("prompts/*.toml",),
              "the model was fine-tuned", resumable=True),
    # issue 12 §0's second route: the reactive demonstrator's own demonstrations, annotated by the
    # same annotator, train an adapter on the same base (the reactive config is in the options)
    StageSpec("reactive-finetune", "models/{variant}-reactive-{weighting}-h{history}",
              ("pretrain",),
              (*SIM, "demos", "detector", "knowledge", "planner", "confidence", "annotate",
               "vlm", "finetune"), ANNOTATE_DATA,
              "the model was fine-tuned on the reactive demonstrator's chains"),
)}  # fmt: skip
"""Every stage, in pipeline order."""


class StageNotReady(ValueError):
    """An upstream stage is missing, incomplete, out of date or damaged."""


@dataclass
class StageRun:
    """What a stage's build function gets: where to write, and whether it resumes."""

    spec: StageSpec
    run: Path
    """The run folder (runs/<preset>)."""
    folder: Path
    """The final output folder."""
    staging: Path
    """Where to write now; swapped in for `folder` when the build returns."""
    resumed: bool
    """True if `staging` holds an interrupted build of the same inputs to continue."""
    manifest: Manifest

    def expect(self, counts: dict[str, int]) -> None:
        """Declare how many items each file or folder will hold ({"val.jsonl": 10}), so that a
        downstream stage meeting an unfinished build can say "val: 6 of 10 demos collected"."""
        self.manifest.expected = [[rel, n] for rel, n in counts.items()]
        self.manifest.write(self.staging)


def spec_folder(spec: StageSpec, run: Path, params: dict | None = None) -> Path:
    return run / spec.folder.format(**(params or {}))


def stage_inputs(spec: StageSpec, preset, run: Path, params: dict | None = None) -> dict:
    """The fingerprint of everything `spec` reads (see the module docstring)."""
    data = {}
    for pattern in spec.data:
        for path in sorted(DATA_DIR.glob(pattern)):
            data[path.relative_to(DATA_DIR).as_posix()] = file_sha256(path)
    world = {"world": WORLD_VERSION} if "house" in spec.sections else {}
    return {
        "schema": spec.schema,
        **world,
        "preset": preset_values(preset, spec.sections),
        "data": data,
        "upstream": {u: manifest_hash(spec_folder(STAGES[u], run)) for u in spec.upstream},
        "params": dict(params or {}),
    }


def run_stage(
    name: str,
    preset,
    run: Path,
    build: Callable[[StageRun], dict],
    params: dict | None = None,
    force: bool = False,
) -> dict:
    """Run stage `name` for `preset` in run folder `run` (see the module docstring). `build`
    writes into `StageRun.staging` and returns the stage's summary; a current stage is skipped
    and returns {"up_to_date": folder}. `force` rebuilds it anyway, discarding an interrupted
    build (which is otherwise resumed, or refused if its inputs differ)."""
    spec, run = STAGES[name], Path(run)
    with hold_run(run, name):
        folder = spec_folder(spec, run, params)
        staging = folder.with_name(folder.name + ".staging")
        _finish_interrupted_swap(folder, staging)
        for up in spec.upstream:
            check_current(up, preset, run, downstream=name)
        covered = _covered(spec, folder, params)  # made with more options than asked for now?
        if covered is not params and _why_rebuild(spec, folder, stage_inputs(
                spec, preset, run, covered))[0] is None:  # fmt: skip
            params = covered
        inputs = stage_inputs(spec, preset, run, params)
        reason, damaged = _why_rebuild(spec, folder, inputs)
        if reason is None and force:
            reason = "--force"
        if reason is None:
            print(f"{name}: up to date ({_show(folder)}/), skipped")
            return {"up_to_date": str(folder)}
        resumed = _prepare_staging(spec, folder, staging, inputs, preset, run, force, damaged)
        progress = _progress(staging, spec) if resumed and not damaged else ""
        tqdm.write(f"{name}: resuming ({progress or reason})" if resumed
                   else f"{name}: building ({reason})")  # fmt: skip
        manifest = Manifest.read(staging) if resumed else Manifest(name, spec.schema, inputs)
        manifest.write(staging)
        faults.set_stage(name)
        try:
            summary = build(StageRun(spec, run, folder, staging, resumed, manifest))
            _swap_in(manifest, folder, staging)
        except BaseException as err:
            # A resumable stage keeps its work when interrupted or crashed; an error in its
            # input (ValueError) or any failure of a short stage leaves no trace.
            if not spec.resumable or isinstance(err, ValueError):
                _discard(staging)
            raise
        finally:
            faults.set_stage(None)
        return summary


@contextmanager
def hold_run(run: Path, name: str) -> Iterator[None]:
    """Hold the run folder's lock for `name` (re-entrant: reproduce holds it across its stages).
    On first taking it, forget earlier checksum results and sweep the temporary files a killed
    run left (under the lock nothing else is writing)."""
    fresh = not lock.is_held(run)
    with lock.hold(run, name):
        if fresh:
            _verified_cache.clear()
            remove_temp_files(run)
        yield


def check_current(name: str, preset, run: Path, downstream: str) -> Manifest:
    """The manifest of stage `name` if it is complete, current and intact; otherwise
    StageNotReady naming the problem and the command to run."""
    spec = STAGES[name]
    for up in spec.upstream:
        check_current(up, preset, run, downstream)
    folder = spec_folder(spec, run)
    fix = f"run `{stage_command(name, preset, run)}`"
    manifest = Manifest.read(folder)
    if manifest is None or not manifest.complete:
        progress = _progress(folder.with_name(folder.name + ".staging"), spec)
        if progress:
            raise StageNotReady(f"{downstream}: `{name}` is unfinished in {_show(run)} "
                                f"({progress}); {fix} to finish it")  # fmt: skip
        raise StageNotReady(f"{downstream}: `{name}` has not been run in {_show(run)}; {fix} first")
    recorded = manifest.inputs.get("params")  # whatever options it ran with
    changes = describe_changes(
        manifest.inputs, stage_inputs(spec, preset, run, recorded), spec.verb
    )
    if changes:
        raise StageNotReady(f"{downstream}: `{name}` is out of date: {changes[0]}; {fix} first")
    problems = _verified(folder, manifest)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        again = "re-collect" if spec.repairable else "rebuild"
        raise StageNotReady(f"{downstream}: {problems[0]}{more}; {fix} to {again} it")
    return manifest


# ---- the steps of run_stage -----------------------------------------------------------------
def _covered(spec: StageSpec, folder: Path, params: dict | None) -> dict | None:
    """The options the folder was made with, if they include every value asked for now in each
    of `spec.subset_options` (and agree on the rest); otherwise the options asked for."""
    manifest = Manifest.read(folder)
    if not spec.subset_options or manifest is None or params is None:
        return params
    recorded = manifest.inputs.get("params", {})
    for key, value in params.items():
        if key in spec.subset_options:
            if not set(value) <= set(recorded.get(key, ())):
                return params
        elif recorded.get(key) != value:
            return params
    return recorded


def _why_rebuild(spec: StageSpec, folder: Path, inputs: dict) -> tuple[str | None, bool]:
    """(why the stage must run, or None if it is current; whether only files are damaged)."""
    manifest = Manifest.read(folder)
    if manifest is None or not manifest.complete:
        return ("first run" if not folder.exists() else "no complete manifest"), False
    changes = describe_changes(manifest.inputs, inputs, spec.verb)
    if changes:
        return "; ".join(changes), False
    problems = _verified(folder, manifest)
    return ("; ".join(problems), True) if problems else (None, False)


def _prepare_staging(spec, folder, staging, inputs, preset, run, force, damaged) -> bool:
    """Make `staging` ready; True if it holds an interrupted build to resume."""
    old = Manifest.read(staging) if staging.exists() else None
    if old is not None and spec.resumable and old.inputs == inputs and not force:
        remove_temp_files(staging)
        return True
    if old is not None and spec.resumable and _progress(staging, spec) and not force:
        changes = describe_changes(old.inputs, inputs, "the unfinished run began")
        raise ValueError(
            f"{_show(staging)} holds an unfinished `{spec.name}` run "
            f"({_progress(staging, spec)}), but {changes[0] if changes else 'its inputs changed'}"
            f": rerun with --force to discard it and start over "
            f"(`{stage_command(spec.name, preset, run)} --force`)"
        )
    _discard(staging)
    if damaged and spec.repairable:
        # a finished output with missing or damaged files: reopen it and redo only the damage
        folder.rename(staging)
        reopened = Manifest.read(staging)
        reopened.complete, reopened.outputs = False, {}
        reopened.write(staging)
        return True
    staging.mkdir(parents=True)
    return False


def _discard(staging: Path) -> None:
    """Delete a staging folder, its manifest first: a deletion cut short is never resumed."""
    (staging / MANIFEST).unlink(missing_ok=True)
    shutil.rmtree(staging, ignore_errors=True)


def _swap_in(manifest: Manifest, folder: Path, staging: Path) -> None:
    """Checksum the staging folder, mark it complete, and swap it in for `folder`."""
    remove_temp_files(staging)
    manifest.outputs = checksums(staging)
    manifest.complete = True
    manifest.write(staging)
    faults.point("swap: manifest written")
    old = folder.with_name(folder.name + ".old")
    if folder.exists():
        folder.rename(old)
        faults.point("swap: old output moved aside")
    staging.rename(folder)
    faults.point("swap: staging moved in")
    shutil.rmtree(old, ignore_errors=True)


def _finish_interrupted_swap(folder: Path, staging: Path) -> None:
    """A run killed between the two renames of `_swap_in`: finish the swap (the staging folder
    is complete) or undo it (it is not)."""
    old = folder.with_name(folder.name + ".old")
    if not old.exists():
        return
    if not folder.exists():
        done = Manifest.read(staging) if staging.exists() else None
        if done is not None and done.complete:
            staging.rename(folder)
        else:
            old.rename(folder)
            return
    shutil.rmtree(old)


_verified_cache: dict[tuple[str, str], list[str]] = {}


def _verified(folder: Path, manifest: Manifest) -> list[str]:
    """`verify`, once per folder and manifest while this process holds the lock (hashing
    400 MB takes a second, and reproduce checks each upstream several times)."""
    key = (str(folder.resolve()), manifest_hash(folder) or "")
    if key not in _verified_cache:
        _verified_cache[key] = verify(folder, manifest, _show(folder))
    return _verified_cache[key]


def _progress(staging: Path, spec: StageSpec) -> str:
    """ "val: 6 of 10 demos collected" for an unfinished staging folder ('' if none)."""
    manifest = Manifest.read(staging) if staging.exists() else None
    if manifest is None or not manifest.expected:
        return ""
    parts = []
    for rel, total in manifest.expected:
        path = staging / rel
        if path.is_dir():
            done = sum(1 for _ in path.iterdir())
        elif path.is_file():
            done = sum(1 for line in path.read_bytes().splitlines() if line.strip())
        else:
            done = 0
        parts.append(f"{Path(rel).stem}: {done} of {total} {spec.unit}")
    return ", ".join(parts)


def _show(path: Path) -> str:
    """A path as messages show it: relative to the working folder, or to the repository (a
    notebook runs in notebooks/), when inside it; absolute otherwise."""
    path = Path(path).resolve()
    for base in (Path.cwd().resolve(), RUNS_DIR.resolve().parent):
        try:
            return path.relative_to(base).as_posix()
        except ValueError:
            continue
    return str(path)
