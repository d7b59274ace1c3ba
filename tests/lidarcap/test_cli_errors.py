"""Filesystem faults on the commands that write: one line on stderr naming the path and the
cause, a non-zero exit, no traceback, and nothing half-written.

Root ignores file modes, so "cannot write here" is an output path under a regular file
(ENOTDIR); a full disk and a read-only filesystem are the write calls raising ENOSPC or EROFS,
as the kernel would (tests/simulate/test_simulate_faults.py fills a real tmpfs where mounting is allowed).
"""

import errno
import os
import pathlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from lidarcap.cli import describe_os_error, main
from common.config import to_dict
from simulate.run import generate
from tests.simulate.test_generate import _files, assets  # noqa: F401  (assets is a fixture)
from tests.realdata.test_kitti import object_tree, scene
from tests.simulate.test_simulate_faults import _small
from tests.fixtures.training import stick_body, tiny_model_config, write_synthetic_split

CMU_RUN = Path(__file__).resolve().parents[2] / "motions" / "assets" / "cmu" / "09_01_run.bvh"


@pytest.fixture(scope="module")
def work(assets, tmp_path_factory):  # noqa: F811
    """Inputs for every command: a simulation config and two finished shards of it, a trained
    tiny checkpoint with its split file, a KITTI tree, and a file to put outputs under."""
    from train.config import TrainConfig
    from train.windows import DataConfig

    d = tmp_path_factory.mktemp("work")
    blocker = d / "blocker"
    blocker.write_text("a regular file\n")
    sim = d / "sim.yaml"
    sim.write_text(yaml.safe_dump(to_dict(_small(assets))))
    shards = [d / f"s{i}" for i in range(2)]
    for i, s in enumerate(shards):
        generate(_small(assets), s, shard=f"{i}/2", progress=False)
    body, body_path = stick_body(d)
    split = write_synthetic_split(d / "split.hdf5", body, n_seq=1, seed=1, frames=(16, 16))
    cfg = TrainConfig(data=DataConfig(train=[split], num_points=32), model=tiny_model_config(), batch_size=1,
                      epochs=1, body=str(body_path), checkpoint_dir=d / "ckpt", progress=False, device="cpu")
    train_cfg = d / "train.yaml"
    train_cfg.write_text(yaml.safe_dump(to_dict(cfg)))
    assert main(["train", "--config", str(train_cfg)]) == 0
    kitti = object_tree(d, scene(np.random.default_rng(2)))
    return {"dir": d, "blocker": blocker, "sim": sim, "shards": shards, "body": body_path, "split": split,
            "train": train_cfg, "ckpt": d / "ckpt" / "last.pt", "kitti": kitti}


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.startswith("lidarcap:")]
    assert len(lines) == 1, err
    return lines[0]


def _commands(w: dict, out: Path) -> dict[str, list[str]]:
    """Each command that writes, with its output at `out`."""
    return {
        "simulate": ["simulate", "--config", str(w["sim"]), "--out", str(out)],
        "simulate merge": ["simulate", "merge", *map(str, w["shards"]), "--out", str(out)],
        "train": ["train", "--config", str(w["train"]), "--set", f"checkpoint_dir={out}"],
        "evaluate": ["evaluate", "--checkpoint", str(w["ckpt"]), "--data", str(w["split"]), "--out", str(out),
                     "--quiet"],
        "export": ["export", "--data", str(w["split"]), "--out", str(out), "--frames", "0:2",
                   "--body", str(w["body"])],
        "motions convert": ["motions", "convert", str(CMU_RUN), "--out", str(out / "run.npz"),
                            "--body", str(w["body"])],
        "data prepare": ["data", "prepare", "kitti", "--root", str(w["kitti"]), "--out", str(out), "--quiet"],
    }


@pytest.mark.parametrize("command", ["simulate", "simulate merge", "train", "evaluate", "export",
                                     "motions convert", "data prepare"])
def test_an_output_under_a_file_is_one_line(work, command, capsys):
    out = work["blocker"] / "sub"
    args = _commands(work, out)[command]
    capsys.readouterr()
    assert main(args) == 1
    line = _one_error_line(capsys)   # naming `out` or the folder in it that could not be made
    assert line.startswith(f"lidarcap: error: {out}") and line.endswith(": Not a directory"), line
    assert work["blocker"].read_text() == "a regular file\n"


def _fail_writes(monkeypatch, code: int, when=lambda path: True) -> None:
    """Writes of whole files through Path.write_bytes (what the atomic writers use) raise `code`,
    without a file name, as write(2) does."""
    real = pathlib.Path.write_bytes

    def write_bytes(self, data):
        if when(self):
            raise OSError(code, os.strerror(code))
        return real(self, data)
    monkeypatch.setattr(pathlib.Path, "write_bytes", write_bytes)


def test_simulate_on_a_full_disk_leaves_no_dataset_and_resumes_to_the_same_bytes(assets, work, tmp_path,  # noqa: F811
                                                                                 monkeypatch, capsys):
    out = tmp_path / "out"
    # The disk fills while the release layout is written: after the train split file.
    _fail_writes(monkeypatch, errno.ENOSPC, lambda p: p.name.startswith(".000003.ply."))
    assert main(["simulate", "--config", str(work["sim"]), "--out", str(out)]) == 1
    ply = out / "labels" / "3d" / "segment" / "1" / "000003.ply"
    assert _one_error_line(capsys) == f"lidarcap: error: no space left on {ply} (No space left on device)"
    assert sorted(p.name for p in out.iterdir()) == ["chunks", "run.json", "simulate_config.yaml"]
    monkeypatch.undo()
    assert main(["simulate", "--config", str(work["sim"]), "--out", str(out), "--resume"]) == 0
    ref = tmp_path / "ref"
    generate(_small(assets), ref, progress=False)
    assert _files(out) == _files(ref)


def test_merge_on_a_full_disk_leaves_out_empty(work, tmp_path, monkeypatch, capsys):
    out = tmp_path / "merged"
    _fail_writes(monkeypatch, errno.ENOSPC, lambda p: p.name.startswith(".test.txt."))
    assert main(["simulate", "merge", *map(str, work["shards"]), "--out", str(out)]) == 1
    assert _one_error_line(capsys) == f"lidarcap: error: no space left on {out / 'test.txt'} (No space left on device)"
    assert not any(out.iterdir())
    monkeypatch.undo()
    assert main(["simulate", "merge", *map(str, work["shards"]), "--out", str(out)]) == 0


def test_export_on_a_read_only_filesystem(work, tmp_path, monkeypatch, capsys):
    out = tmp_path / "ply"
    _fail_writes(monkeypatch, errno.EROFS)
    assert main(_commands(work, out)["export"]) == 1
    line = _one_error_line(capsys)
    assert line.startswith(f"lidarcap: error: {out}/") and line.endswith(".ply: Read-only file system")
    assert not [p for p in out.rglob("*") if p.is_file()]


def test_prepare_when_hdf5_fails_to_write(work, tmp_path, monkeypatch, capsys):
    """h5py raises OSError with the errno and its own message, naming no file: the line names the split file."""
    from common import layout

    def full(self, key, arr):
        raise OSError(errno.ENOSPC, "Can't synchronously write data (file write failed: ...)")
    monkeypatch.setattr(layout.SplitWriter, "_extend", full)
    out = tmp_path / "prep"
    assert main(_commands(work, out)["data prepare"]) == 1
    target = out / "kitti_training.hdf5"
    assert _one_error_line(capsys) == f"lidarcap: error: no space left on {target} (No space left on device)"
    assert not target.exists() and not list(out.glob("*.part"))


def test_describe_os_error():
    assert describe_os_error(OSError(errno.ENOSPC, "No space left on device", "/d/x")) == \
        "no space left on /d/x (No space left on device)"
    assert describe_os_error(PermissionError(errno.EACCES, "Permission denied", "/a", None, "/b")) == \
        "/a -> /b: Permission denied"
    # h5py names the file only inside a message that spans lines: kept whole, on one line.
    assert describe_os_error(OSError("Unable to open file (name = '/x.h5',\n errno = 2)")) == \
        "Unable to open file (name = '/x.h5', errno = 2)"
