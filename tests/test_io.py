"""Tests for clcot_kit.core.io: atomic writes and BOM-tolerant reading."""

from __future__ import annotations

import stat

import pytest

from clcot_kit.core.io import read_text, write_atomic


def test_write_atomic_writes_text_and_bytes_and_makes_folders(tmp_path):
    path = write_atomic(tmp_path / "a" / "b" / "notes.txt", "héllo\n")
    assert path == tmp_path / "a" / "b" / "notes.txt"
    assert path.read_bytes() == "héllo\n".encode()  # UTF-8, no BOM, newline kept as is
    write_atomic(path, b"\x00\x01raw")
    assert path.read_bytes() == b"\x00\x01raw"
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # readable by others, as artefacts are
    assert sorted(p.name for p in path.parent.iterdir()) == ["notes.txt"]  # no temp file left


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temp_file(tmp_path):
    path = write_atomic(tmp_path / "table.md", "old\n")
    with pytest.raises(TypeError):
        write_atomic(path, 42)  # fails after the temporary file was made
    assert path.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["table.md"]


def test_read_text_drops_a_byte_order_mark_and_nothing_else(tmp_path):
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbfname,id\r\nsofa,5\n")
    assert read_text(bom) == "name,id\nsofa,5\n"  # text mode: universal newlines as well
    plain = tmp_path / "plain.csv"
    plain.write_text("\ufeff is only dropped at the start: \ufeff", encoding="utf-8")
    assert read_text(plain) == " is only dropped at the start: \ufeff"
