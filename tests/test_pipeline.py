"""Smoke tests of every entry point on the tiny preset, and byte-for-byte determinism."""

from __future__ import annotations

import hashlib
import json
import shutil

from clcot_kit.__main__ import main


def _digest(folder):
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.suffix != ".png"  # PNG bytes depend on the matplotlib build
    }


def test_reproduce_runs_and_is_deterministic(tiny_reference, tmp_path, capsys):
    """Tiny reproduced twice, byte for byte: the session's `tiny_reference` (conftest.py; a fresh
    `python -m clcot_kit` process) and `main` here, in a process other tests have used."""
    assert main(["reproduce", "--preset", "tiny", "--out", str(tmp_path / "a")]) == 0
    a, b = _digest(tmp_path / "a" / "tiny"), _digest(tiny_reference.root / "tiny")
    assert a == b and "episodes/val.jsonl" in a and "sim/random_agent.md" in a
    assert "demos/raw/train.jsonl" in a and "demos/clean/table_one.md" in a
    for variant in ("pure_text", "standard_cot", "hcot"):
        assert f"qa/{variant}/samples.jsonl" in a and f"qa/{variant}/hd70k.internvl.jsonl" in a
    assert any(k.startswith("demos/raw/frames/train/") and k.endswith(".npz") for k in a)
    assert (tmp_path / "a" / "tiny" / "houses" / "houses.png").stat().st_size > 1000
    table = (tmp_path / "a" / "tiny" / "sim" / "random_agent.md").read_text()
    assert "| all | 6 |" in table and "SPL" in table


def test_each_stage_alone_and_seed_changes_episodes(tmp_path):
    for stage in ("houses", "episodes", "random-agent"):
        assert main([stage, "--preset", "tiny", "--out", str(tmp_path / "s0")]) == 0
    assert main(["episodes", "--preset", "tiny", "--seed", "1", "--out", str(tmp_path / "s1")]) == 0
    zero = (tmp_path / "s0" / "tiny" / "episodes" / "val.jsonl").read_text()
    one = (tmp_path / "s1" / "tiny-seed1" / "episodes" / "val.jsonl").read_text()
    assert zero != one
    assert json.loads(zero.splitlines()[0])["preset"] == "tiny"


def test_a_hand_edited_episode_file_is_named_and_the_rebuild_command_given(tmp_path, capsys):
    assert main(["episodes", "--preset", "tiny", "--out", str(tmp_path)]) == 0
    (tmp_path / "tiny" / "episodes" / "val.jsonl").write_text('{"episode_id": 1}\n')
    assert main(["random-agent", "--preset", "tiny", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "episodes/val.jsonl is corrupted or changed since it was written" in err
    assert f"python -m clcot_kit episodes --preset tiny --out {tmp_path}" in err
    assert not (tmp_path / "tiny" / "sim").exists()
    assert main(["episodes", "--preset", "tiny", "--out", str(tmp_path)]) == 0  # rebuilt
    assert "corrupted or changed" in capsys.readouterr().out
    assert json.loads((tmp_path / "tiny" / "episodes" / "val.jsonl").read_text().split("\n")[0])


def test_clean_without_demos_says_what_to_run(tmp_path, capsys):
    assert main(["clean", "--preset", "tiny", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    # the hint names --out, so pasting it writes where clean reads
    assert f"python -m clcot_kit demos --preset tiny --out {tmp_path}" in err


def test_annotate_without_cleaned_demos_says_what_to_run(tmp_path, capsys):
    assert main(["annotate", "--preset", "tiny", "--out", str(tmp_path)]) == 2
    # the first stage missing upstream, with the command that makes it
    assert f"python -m clcot_kit demos --preset tiny --out {tmp_path}" in capsys.readouterr().err


def test_demo_and_annotation_stages_alone(tiny_interrupted_demos, tiny_reference, tmp_path, capsys):
    """`demos` alone finishes a collection a Ctrl-C stopped (the session's, conftest.py: `demos`
    on an empty folder; finishing it costs less than collecting again) to the bytes of an
    uninterrupted run, then the later stages alone."""
    shutil.copytree(tiny_interrupted_demos, tmp_path / "tiny")
    out = ["--preset", "tiny", "--out", str(tmp_path)]
    assert main(["demos", *out]) == 0
    assert "demos: resuming (" in capsys.readouterr().out
    raw = _digest(tmp_path / "tiny" / "demos" / "raw")
    assert raw == _digest(tiny_reference.root / "tiny" / "demos" / "raw")
    assert main(["clean", *out]) == 0
    table = (tmp_path / "tiny" / "demos" / "clean" / "table_one.md").read_text()
    assert "HD-35k-C16" in table and "70,176" in table  # ours beside the paper's
    assert main(["annotate", *out, "--variant", "standard_cot"]) == 0
    qa = tmp_path / "tiny" / "qa"
    assert (qa / "standard_cot" / "samples.jsonl").exists() and not (qa / "hcot").exists()
    assert main(["export", *out, "--variant", "standard_cot", "--dataset", "hd35k_c16"]) == 0
    export = tmp_path / "tiny" / "exports" / "standard_cot-hd35k_c16"
    first = json.loads((export / "hd35k_c16.internvl.jsonl").read_text().split("\n")[0])
    meta = json.loads((export / "meta.json").read_text())["standard_cot_hd35k_c16"]
    assert meta["root"] == "../../qa" and (export / meta["root"] / first["image"]).exists()
    assert (
        first["conversations"][0]["value"].startswith("<image>\n")
        and (qa / first["image"]).exists()
    )
    assert main(["export", *out, "--variant", "standard_cot", "--dataset", "hd99k"]) == 2
    assert "no dataset 'hd99k'; allowed values: hd70k" in capsys.readouterr().err


def test_a_bad_preset_variable_is_one_line_and_exit_2(monkeypatch, capsys):
    monkeypatch.setenv("CLCOT_PRESET", "huge")
    assert main(["houses"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: unknown preset 'huge'; allowed values: tiny, small, paper"]


def test_a_file_where_the_output_folder_should_be_is_one_line(tmp_path, capsys):
    (tmp_path / "tiny").write_text("not a folder")
    assert main(["episodes", "--preset", "tiny", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: episodes could not write its outputs")
    assert str(tmp_path / "tiny") in err[0]


def test_a_stage_not_implemented_is_one_line(monkeypatch, tmp_path, capsys):
    from clcot_kit import __main__ as cli

    def unfinished(preset, out, force=False):
        raise NotImplementedError("houses: this generator option is not implemented")

    monkeypatch.setitem(cli.STAGES, "houses", unfinished)
    assert main(["houses", "--preset", "tiny", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == ("error: houses: this generator option is not implemented\n")


def test_rerun_hints_add_seed_and_out_only_when_needed(tmp_path):
    from clcot_kit.core.config import get_preset
    from clcot_kit.core.runs import run_dir, stage_command

    tiny = get_preset("tiny")
    assert stage_command("clean", tiny, run_dir(tiny)) == "python -m clcot_kit clean --preset tiny"
    seeded = get_preset("tiny", seed=3)
    hint = stage_command("demos", seeded, run_dir(seeded, tmp_path))
    assert hint == f"python -m clcot_kit demos --preset tiny --seed 3 --out {tmp_path}"


def test_a_loader_with_only_a_folder_still_names_the_full_command(tmp_path):
    import pytest

    from clcot_kit.hcot.qa import load_dataset

    with pytest.raises(ValueError) as err:
        load_dataset(tmp_path / "tiny-seed2" / "qa", "hcot", "hd70k")
    hint = f"python -m clcot_kit annotate --preset tiny --seed 2 --out {tmp_path}"
    assert hint in str(err.value)
