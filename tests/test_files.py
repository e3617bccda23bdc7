"""write_text_atomic: whole or nothing, and a rewrite keeps the file's permissions."""

import os
import stat

import pytest
from hypothesis import given
from hypothesis import strategies as st

from lerobot_triman.files import write_text_atomic


def mode_of(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@given(st.sampled_from([0o600, 0o640, 0o644, 0o664, 0o444]))
def test_a_rewrite_keeps_the_files_mode(tmp_path_factory, mode):
    path = tmp_path_factory.mktemp("mode") / "annotations.jsonl"
    path.write_text("old\n")
    path.chmod(mode)
    write_text_atomic(path, "new\n")
    assert path.read_text() == "new\n" and mode_of(path) == mode


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o077])
def test_a_new_file_gets_what_the_umask_gives_and_an_explicit_mode_wins(tmp_path, umask):
    old = os.umask(umask)
    try:
        write_text_atomic(tmp_path / "new.json", "{}\n")
        write_text_atomic(tmp_path / "rules", "x\n", mode=0o644)
    finally:
        os.umask(old)
    assert mode_of(tmp_path / "new.json") == 0o666 & ~umask
    assert mode_of(tmp_path / "rules") == 0o644


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "report.json"
    path.write_text("old\n")

    def fail(*_):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        write_text_atomic(path, "new\n")
    assert path.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["report.json"]
