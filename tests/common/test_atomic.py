"""Atomic writes: a fresh temporary name beside the file, renamed into place when complete."""

import os
import stat

import pytest

from common.atomic import TEMP_NAME, atomic_path


def test_the_writer_creates_the_temporary_file_and_gets_plain_permissions(tmp_path):
    target = tmp_path / "sub" / "data.bin"
    with atomic_path(target) as tmp:
        # Nothing there yet: a writer that opened an existing file would truncate it, which
        # makes ext4 write the whole file back when it is closed.
        assert not tmp.exists() and tmp.parent == target.parent and TEMP_NAME.fullmatch(tmp.name)
        with open(tmp, "xb") as fh:
            fh.write(b"abc")
        assert not target.exists()
    assert target.read_bytes() == b"abc" and sorted(p.name for p in target.parent.iterdir()) == ["data.bin"]
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask


def test_nothing_is_left_when_the_writer_fails_or_writes_nothing(tmp_path):
    target = tmp_path / "data.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("boom")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["data.bin"]
    with pytest.raises(FileNotFoundError) as err:
        with atomic_path(target):
            pass
    assert err.value.filename == str(target) and target.read_bytes() == b"old"
