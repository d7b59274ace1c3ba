"""`simulate` and `simulate merge` under faults and hostile inputs: chunks that name paths
outside --out or are damaged, a full disk, leftovers of a killed run, a failed start, two
runs on one --out, and sequences too long for memory."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from common import layout
from common.atomic import LOCK_NAME, locked, sweep_temporaries
from lidarcap.cli import main as cli_main
from common.config import ConfigError, to_dict
from common.errors import InputError
from simulate import memory, run
from simulate.assembly import merge
from simulate.chunks import chunk_path
from simulate.run import generate
from tests.simulate.test_generate import _cfg, _files, assets, interrupt_second_sequence  # noqa: F401  (assets is a fixture)

ROOT = Path(__file__).resolve().parents[2]
# Two train sequences and one test sequence of 8 frames; no pictures (matplotlib is slow).
SMALL = {"train.sequences": 2, "train.frames": 8, "test.frames": 8, "output.summary": False}


def _small(assets, **changes):
    return _cfg(assets, **{**SMALL, **changes})


@pytest.fixture(scope="module")
def reference(assets, tmp_path_factory):
    """An uninterrupted run of the small config."""
    out = tmp_path_factory.mktemp("ref") / "out"
    generate(_small(assets), out, progress=False)
    return out


@pytest.fixture(scope="module")
def shards(assets, tmp_path_factory):
    """Shards 0/2 and 1/2 of the small config (copied per test before being damaged)."""
    root = tmp_path_factory.mktemp("shards")
    dirs = [root / f"s{i}" for i in range(2)]
    for i, d in enumerate(dirs):
        generate(_small(assets), d, shard=f"{i}/2", progress=False)
    return dirs


def _copy(dirs, dest: Path) -> list[Path]:
    return [Path(shutil.copytree(d, dest / d.name)) for d in dirs]


def _all_files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file()}


def _rewrite_chunk(path: Path, **meta_changes) -> None:
    """Rewrite a chunk file as a hostile machine could: same arrays, other metadata."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    meta.update(meta_changes)
    arrays["meta"] = np.array(json.dumps(meta))
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _interrupted_before_assembly(cfg, out: Path, monkeypatch) -> None:
    """A run killed after all its chunks were written, before the dataset was assembled."""
    def stop(*args):
        raise KeyboardInterrupt
    with monkeypatch.context() as m:
        m.setattr(run, "assemble", stop)
        with pytest.raises(KeyboardInterrupt):
            generate(cfg, out, progress=False)


def _errors(stderr: str) -> list[str]:
    """The error lines of a CLI run's stderr (the progress bar writes there too); never a traceback."""
    assert "Traceback" not in stderr
    return [line for line in stderr.splitlines() if line.startswith("lidarcap: ")]


def _empty_or_missing(out: Path) -> bool:
    return not out.exists() or not any(out.iterdir())


# ------------------------------------------------------------------ path traversal

def test_merge_refuses_a_chunk_whose_name_leaves_out(shards, tmp_path):
    s0, s1 = _copy(shards, tmp_path / "in")
    chunk = s0 / "chunks" / "seq_000000.npz"
    # From out/labels/3d/segment/<name>/ four levels up is out's parent: tmp_path/"x".
    _rewrite_chunk(chunk, name="../../../../x")
    before = _all_files(tmp_path)
    out = tmp_path / "m"
    with pytest.raises(InputError, match=rf"{chunk}: field 'meta.name': expected a sequence name"):
        merge([s0, s1], out)
    assert _all_files(tmp_path) == before   # nothing written anywhere: no PLY, JSON or train.txt
    assert not (tmp_path / "x").exists() and _empty_or_missing(out)


def test_merge_refuses_a_chunk_of_another_sequence(shards, tmp_path):
    s0, s1 = _copy(shards, tmp_path / "in")
    chunk = s0 / "chunks" / "seq_000000.npz"
    _rewrite_chunk(chunk, name="2")   # a valid name, but not sequence 1's: it would overwrite sequence 2
    with pytest.raises(InputError, match=rf"{chunk}: field 'meta.name': expected '1'"):
        merge([s0, s1], tmp_path / "m")
    assert _empty_or_missing(tmp_path / "m")


def test_resume_refuses_a_chunk_whose_name_leaves_out(assets, tmp_path, monkeypatch):
    cfg = _small(assets)
    out = tmp_path / "run" / "out"
    _interrupted_before_assembly(cfg, out, monkeypatch)
    chunk = chunk_path(out, 2)
    _rewrite_chunk(chunk, name="../../../../../x")
    before = _all_files(tmp_path)
    with pytest.raises(InputError, match=rf"{chunk}: field 'meta.name'"):
        generate(cfg, out, resume=True, progress=False)
    assert _all_files(tmp_path) == before
    assert sorted(p.name for p in out.iterdir()) == ["chunks", "run.json", "simulate_config.yaml"]


# ------------------------------------------------------------------ damaged chunks

@pytest.mark.parametrize("damage", ["empty", "truncated", "not a zip"])
def test_merge_refuses_a_damaged_chunk_and_leaves_nothing(shards, tmp_path, damage):
    s0, s1 = _copy(shards, tmp_path / "in")
    chunk = s1 / "chunks" / "seq_000001.npz"   # the second train sequence: the first is written by then
    data = chunk.read_bytes()
    chunk.write_bytes({"empty": b"", "truncated": data[: len(data) // 2], "not a zip": b"\x93NUMPY" + data}[damage])
    out = tmp_path / "m"
    with pytest.raises(InputError, match=rf"{chunk}: unreadable chunk file"):
        merge([s0, s1], out)
    assert _empty_or_missing(out)


def test_a_damaged_chunk_on_resume_is_named_and_a_rerun_repairs_it(assets, reference, tmp_path, monkeypatch, capsys):
    cfg = _small(assets)
    out = tmp_path / "out"
    _interrupted_before_assembly(cfg, out, monkeypatch)
    chunk = chunk_path(out, 1)
    chunk.write_bytes(chunk.read_bytes()[:100])
    cfg_path = tmp_path / "small.yaml"
    cfg_path.write_text(yaml.safe_dump(to_dict(cfg)))
    args = ["simulate", "--config", str(cfg_path), "--out", str(out), "--resume"]
    assert cli_main(args) == 2
    err = _errors(capsys.readouterr().err)
    assert len(err) == 1 and err[0].startswith(f"lidarcap: error: {chunk}: unreadable chunk file")
    assert not (out / "labels").exists() and not (out / "lidarcap_train.hdf5").exists()
    chunk.unlink()   # as the message says
    assert cli_main(args) == 0
    assert _files(out) == _files(reference)


# ------------------------------------------------------------------ disk full

def _tmpfs(where: Path, size: int) -> bool:
    where.mkdir()
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True).returncode == 0


def _cli(*args: str) -> subprocess.CompletedProcess:
    """The CLI in its own process: a crash (signal) shows as a negative return code."""
    return subprocess.run([sys.executable, "-m", "lidarcap.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


def test_a_full_disk_is_one_line_and_resume_gives_the_same_bytes(assets, reference, shards, tmp_path, capsys):
    cfg = _small(assets)
    # Room for the chunks (whole 4 KiB pages; the shards' chunks are the same bytes) and the
    # small files, not for the split files.
    page = 4096
    room = sum(-(-p.stat().st_size // page) * page for d in shards for p in (d / "chunks").iterdir()) + 16 * page
    disk = tmp_path / "disk"
    if not _tmpfs(disk, room):
        pytest.skip("mounting a tmpfs needs root (the same fault without it: test_layout's RLIMIT_FSIZE test)")
    try:
        cfg_path = tmp_path / "small.yaml"
        cfg_path.write_text(yaml.safe_dump(to_dict(cfg)))
        out = disk / "out"
        bad = _cli("simulate", "--config", str(cfg_path), "--out", str(out))
        # Before the fix: a traceback, then a segfault (-11) as HDF5 failed again while closing.
        assert bad.returncode == 1, bad.stderr
        # The split file's rows are buffered, so the first file to fill may be a release file.
        err = _errors(bad.stderr)
        assert len(err) == 1 and err[0].startswith(f"lidarcap: error: no space left on {out}/"), err
        assert err[0].endswith(" (No space left on device)")
        # Nothing half-written: the chunks and the run's own files, no dataset files, no temporaries.
        assert sorted(p.name for p in out.iterdir()) == ["chunks", "run.json", "simulate_config.yaml"]
        assert sorted(p.name for p in (out / "chunks").iterdir()) == [f"seq_{i:06d}.npz" for i in range(3)]
        subprocess.run(["mount", "-o", "remount,size=64m", str(disk)], check=True)
        assert cli_main(["simulate", "--config", str(cfg_path), "--out", str(out), "--resume"]) == 0
        assert _files(out) == _files(reference)
    finally:
        subprocess.run(["umount", str(disk)], check=True)


# ------------------------------------------------------------------ killed runs

def test_resume_sweeps_the_temporaries_of_a_killed_run(assets, reference, tmp_path, monkeypatch):
    cfg = _small(assets)
    out = tmp_path / "out"
    interrupt_second_sequence(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        generate(cfg, out, progress=False)
    monkeypatch.undo()
    # What kill -9 leaves mid-write: temporaries of a chunk, of a split file and of an assembly.
    (out / "chunks" / ".seq_000001.npz.k3j4h5g6.part").write_bytes(b"x" * 5000)
    (out / ".lidarcap_train.hdf5.q1w2e3r4.part").write_bytes(b"x" * 5000)
    stage = out / ".assemble.zz9x8c7v.part"
    (stage / "labels").mkdir(parents=True)
    (stage / "train.txt").write_text("1\n")
    generate(cfg, out, resume=True, progress=False)
    assert _files(out) == _files(reference)


def test_sweep_removes_only_our_temporaries(tmp_path):
    ours = [tmp_path / ".a.npz.abcdefgh.part", tmp_path / "sub" / ".b.ply.12345678.part"]
    theirs = [tmp_path / "notes.part", tmp_path / ".hidden", tmp_path / "sub" / "x.ply", tmp_path / ".part"]
    for p in ours + theirs:
        p.parent.mkdir(exist_ok=True)
        p.write_text("x")
    (tmp_path / ".dir.abcdefgh.part").mkdir()
    (tmp_path / ".dir.abcdefgh.part" / "inside").write_text("x")
    removed = sweep_temporaries(tmp_path)
    assert sorted(removed) == sorted(ours + [tmp_path / ".dir.abcdefgh.part"])
    assert all(p.exists() for p in theirs) and not any(p.exists() for p in ours)


# ------------------------------------------------------------------ failed starts

def test_a_failed_start_writes_nothing(assets, tmp_path, capsys):
    cfg = _small(assets)
    cfg_path = tmp_path / "small.yaml"
    cfg_path.write_text(yaml.safe_dump(to_dict(cfg)))
    out = tmp_path / "out"
    args = ["simulate", "--config", str(cfg_path), "--out", str(out)]
    assert cli_main(args + ["--set", "sensor=no-such"]) == 2
    assert "no-such" in capsys.readouterr().err
    assert not out.exists()
    # A clip file that is no clip, and a style value out of range: found before anything is written.
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"junk")
    assert cli_main(args + ["--set", f"motions.clips=[{junk}]"]) == 2
    assert "junk.npz" in capsys.readouterr().err
    assert cli_main(args + ["--set", "motions.kinds=[waving]",
                            "--set", "motions.style={waving: {speed: [1.0, 50.0]}}"]) == 2
    assert "motions.style.waving" in capsys.readouterr().err
    assert not out.exists()
    # The corrected run starts as if nothing had happened; --resume of it then finds it finished.
    assert cli_main(args) == 0
    assert cli_main(args + ["--resume"]) == 0


# ------------------------------------------------------------------ one run per --out

def test_a_second_run_on_a_locked_out_fails_at_once(assets, tmp_path, capsys):
    cfg = _small(assets)
    out = tmp_path / "out"
    with locked(out):
        with pytest.raises(InputError, match=rf"{out} is in use by PID {os.getpid()}"):
            generate(cfg, out, resume=True, progress=False)
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]   # nothing else was written
    assert not out.exists() or not any(out.iterdir())


def test_the_lock_holds_across_processes_and_dies_with_its_owner(assets, reference, tmp_path, capsys):
    cfg = _small(assets)
    cfg_path = tmp_path / "small.yaml"
    cfg_path.write_text(yaml.safe_dump(to_dict(cfg)))
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom common.atomic import locked\n"
                               "with locked(sys.argv[1]):\n    print('held', flush=True)\n    time.sleep(60)\n",
         str(out)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        args = ["simulate", "--config", str(cfg_path), "--out", str(out), "--resume"]
        assert cli_main(args) == 2
        assert _errors(capsys.readouterr().err) == [
            f"lidarcap: error: {out} is in use by PID {holder.pid}; wait for that run to end or choose another --out"]
    finally:
        holder.kill()   # kill -9: the kernel drops the lock, the stale lock file stays behind
        holder.wait()
    assert (out / LOCK_NAME).exists()
    assert cli_main(args) == 0
    assert _files(out) == _files(reference)


# ------------------------------------------------------------------ memory

def test_frame_bytes_from_the_layout(assets):
    # pose 72 + shape 10 + trans 3 + point_clouds 512 x 3 + points_num 1 + full_joints 24 x 3 doubles,
    # body_label and boundary_label 512 doubles each, seq_id, frame_id, distance, sensor_height,
    # sensor_id (8 bytes each) and is_pad (1 byte).
    plain = (72 + 10 + 3 + 1536 + 1 + 72 + 2 * 512) * 8 + 5 * 8 + 1
    assert memory.frame_bytes(_small(assets)) == plain == 21785
    # IMU: acceleration and angular rate of 17 segments, 3 doubles each.
    assert memory.frame_bytes(_small(assets, **{"output.imu": True})) == plain + 2 * 17 * 3 * 8


def test_a_sequence_too_long_for_memory_is_refused_before_anything_runs(assets, tmp_path, capsys):
    per = memory.MEMORY_COPIES * 21785
    buffer = 2 * layout.FLUSH_BYTES      # the split writer's, once per run
    fits = _small(assets, **{"test.frames": 1000})
    memory.check_memory(fits, available=1000 * per + buffer)
    with pytest.raises(ConfigError, match=r"test\.frames: 1001 frames .* of at most 1000 frames"):
        memory.check_memory(_small(assets, **{"test.frames": 1001}), available=1000 * per + buffer)
    with pytest.raises(ConfigError, match=r"x 2 workers.* of at most 500 frames"):
        memory.check_memory(fits, workers=2, available=1000 * per + buffer)
    # The case on this machine: 10 million frames is some 609 GiB (3 x 21785 bytes a frame).
    cfg_path = tmp_path / "small.yaml"
    cfg_path.write_text(yaml.safe_dump(to_dict(_small(assets))))
    out = tmp_path / "out"
    assert cli_main(["simulate", "--config", str(cfg_path), "--out", str(out), "--set", "train.frames=10000000"]) == 2
    err = _errors(capsys.readouterr().err)
    assert len(err) == 1 and err[0].startswith("lidarcap: error: train.frames: 10000000 frames in one sequence "
                                               "need about 608.7 GiB") and "memory" in err[0]
    assert not out.exists()
