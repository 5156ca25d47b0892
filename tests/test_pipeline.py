"""Smoke tests of every entry point on the tiny preset, and byte-for-byte determinism."""

from __future__ import annotations

import hashlib
import json

from clcot_kit.__main__ import main


def _digest(folder):
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.suffix != ".png"  # PNG bytes depend on the matplotlib build
    }


def test_reproduce_runs_and_is_deterministic(tmp_path, capsys):
    assert main(["reproduce", "--preset", "tiny", "--out", str(tmp_path / "a")]) == 0
    assert main(["reproduce", "--preset", "tiny", "--out", str(tmp_path / "b")]) == 0
    a, b = _digest(tmp_path / "a" / "tiny"), _digest(tmp_path / "b" / "tiny")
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


def test_bad_episode_file_gives_a_clear_error(tmp_path, capsys):
    folder = tmp_path / "tiny" / "episodes"
    folder.mkdir(parents=True)
    (folder / "val.jsonl").write_text('{"episode_id": 1}\n')
    assert main(["random-agent", "--preset", "tiny", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "val.jsonl:1" in err and "missing field" in err


def test_clean_without_demos_says_what_to_run(tmp_path, capsys):
    assert main(["clean", "--preset", "tiny", "--out", str(tmp_path)]) == 2
    assert "python -m clcot_kit demos --preset tiny" in capsys.readouterr().err


def test_annotate_without_cleaned_demos_says_what_to_run(tmp_path, capsys):
    assert main(["annotate", "--preset", "tiny", "--out", str(tmp_path)]) == 2
    assert "python -m clcot_kit clean --preset tiny" in capsys.readouterr().err


def test_demo_and_annotation_stages_alone(tmp_path, capsys):
    out = ["--preset", "tiny", "--out", str(tmp_path)]
    assert main(["demos", *out]) == 0
    assert main(["clean", *out]) == 0
    table = (tmp_path / "tiny" / "demos" / "clean" / "table_one.md").read_text()
    assert "HD-35k-C16" in table and "70,176" in table  # ours beside the paper's
    assert main(["annotate", *out, "--variant", "standard_cot"]) == 0
    qa = tmp_path / "tiny" / "qa"
    assert (qa / "standard_cot" / "samples.jsonl").exists() and not (qa / "hcot").exists()
    assert main(["export", *out, "--variant", "standard_cot", "--dataset", "hd35k_c16"]) == 0
    first = json.loads(
        (qa / "standard_cot" / "hd35k_c16.internvl.jsonl").read_text().split("\n")[0]
    )
    assert (
        first["conversations"][0]["value"].startswith("<image>\n")
        and (qa / first["image"]).exists()
    )
    assert main(["export", *out, "--variant", "standard_cot", "--dataset", "hd99k"]) == 2
    assert "no dataset 'hd99k'; allowed values: hd70k" in capsys.readouterr().err
