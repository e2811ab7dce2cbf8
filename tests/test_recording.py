"""Output files: written whole or not at all, readable like any other tool's output."""

from __future__ import annotations

import stat

import pytest

from vdm_traffic.recording import write_json, write_table


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_written_files_respect_the_umask(tmp_path, monkeypatch, umask):
    import vdm_traffic.recording as R
    monkeypatch.setattr(R, "_UMASK", umask)  # the process's umask, read once at import
    paths = [write_json({"a": 1}, tmp_path / "s.json"), write_table({"x": [1.0]}, tmp_path / "t.parquet")]
    for p in paths:
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask  # mkstemp alone would make 0600
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_failed_write_leaves_no_file(tmp_path):
    def boom(tmp):
        raise OSError(28, "No space left on device")

    from vdm_traffic.recording import atomic_write
    with pytest.raises(OSError):
        atomic_write(tmp_path / "x.json", boom)
    assert list(tmp_path.iterdir()) == []
    write_json({"ok": True}, tmp_path / "y.json")
    write_table({"x": [1.0]}, tmp_path / "z.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["y.json", "z.csv"]
