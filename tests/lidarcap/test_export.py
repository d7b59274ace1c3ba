"""`lidarcap export`: scan points as `points_num` says, and one-line errors for bad input."""

from __future__ import annotations

import numpy as np
import pytest

from lidarcap.cli import main
from common.layout import fix_points_num, write_split
from tests.fixtures.training import stick_body


def _read_ply_points(path) -> np.ndarray:
    """The vertices of a binary little-endian PLY of double x, y, z, read by hand."""
    raw = path.read_bytes()
    header, _, body = raw.partition(b"end_header\n")
    n = int(next(line.split()[2] for line in header.decode().splitlines() if line.startswith("element vertex")))
    assert b"property double x" in header and len(body) == n * 24
    return np.frombuffer(body, "<f8").reshape(n, 3)


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    _, body_path = stick_body(d)
    rs = np.random.default_rng(4)
    n = 16
    raw40 = rs.normal(0.0, 0.3, (40, 3))
    clouds = rs.normal(0.0, 0.3, (n, 512, 3))
    clouds[0] = fix_points_num(raw40, rs)     # 40 scanned points, repeated by the 512 rule
    clouds[1] = 0.0                           # scanned nothing: a filled-in cloud of zeros
    counts = np.full(n, 512.0)
    counts[0], counts[1] = 40, 0
    frames = dict(pose=rs.normal(0, 0.2, (n, 72)), shape=np.zeros((n, 10)), trans=rs.normal(0, 2, (n, 3)),
                  point_clouds=clouds, points_num=counts, full_joints=rs.normal(0, 0.5, (n, 24, 3)))
    path = write_split(d / "split.hdf5", frames)
    return d, path, body_path, raw40, clouds, frames


def test_scan_points_follow_points_num(split, tmp_path):
    d, path, body_path, raw40, clouds, _ = split
    out = tmp_path / "ply"
    assert main(["export", "--data", str(path), "--out", str(out), "--frames", "0:3",
                 "--body", str(body_path)]) == 0
    np.testing.assert_array_equal(_read_ply_points(out / "scan" / "000000.ply"), raw40)
    assert _read_ply_points(out / "scan" / "000001.ply").shape == (0, 3)
    np.testing.assert_array_equal(_read_ply_points(out / "scan" / "000002.ply"), clouds[2])
    assert sorted(p.name for p in (out / "gt").iterdir()) == ["000000.ply", "000001.ply", "000002.ply"]


def test_frame_ranges(split, tmp_path):
    d, path, body_path, *_ = split
    for text, names in [("14:", ["000014.ply", "000015.ply"]), (":1", ["000000.ply"]),
                        ("-1:", ["000015.ply"])]:
        out = tmp_path / text.replace(":", "_")
        assert main(["export", "--data", str(path), "--out", str(out), f"--frames={text}",
                     "--body", str(body_path)]) == 0
        assert sorted(p.name for p in (out / "scan").iterdir()) == names


def _predictions(path, **arrays):
    np.savez(path, **arrays)
    return path


def test_bad_inputs_are_one_line_errors(split, tmp_path, capsys):
    d, path, body_path, *_, frames = split
    n = len(frames["pose"])
    no_pose = _predictions(tmp_path / "no_pose.npz", gt_pose=np.zeros((n, 72)))
    short = _predictions(tmp_path / "short.npz", pred_pose=np.zeros((n - 1, 72)))
    wrong = _predictions(tmp_path / "wrong.npz", pred_pose=np.zeros((n, 24, 3)))
    nan = np.zeros((n, 72))
    nan[5, 3] = np.nan
    nan = _predictions(tmp_path / "nan.npz", pred_pose=nan)
    objects = _predictions(tmp_path / "objects.npz", pred_pose=np.array([None] * n, dtype=object))
    single = tmp_path / "single.npy"
    np.save(single, np.zeros((n, 72)))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK\x03\x04 not really a zip")
    bad_num = dict(frames, points_num=np.where(np.arange(n) == 3, 1.5, 512.0))
    bad_split = write_split(tmp_path / "bad_num.hdf5", bad_num)
    out = tmp_path / "out"
    cases = [
        (["--frames", "a:b"], "--frames: expected START:STOP with whole numbers (e.g. 0:32 or 100:), got 'a:b'"),
        (["--frames", "1:2:3"], "--frames: expected START:STOP"),
        (["--frames", "5"], "--frames: expected START:STOP"),
        (["--frames", "20:30"], "--frames selects no frame of the 16"),
        (["--predictions", str(objects)], f"{objects}: 'pred_pose' is unreadable (ValueError: Object arrays"),
        (["--predictions", str(no_pose)], f"{no_pose}: key 'pred_pose' is missing (it holds ['gt_pose'])"),
        (["--predictions", str(short)], f"{short}: 15 predicted frames for 16 frames"),
        (["--predictions", str(wrong)], f"{wrong}: 'pred_pose': expected numbers of shape (frames, 72), "
                                        f"got shape (16, 24, 3)"),
        (["--predictions", str(nan)], f"{nan}: 'pred_pose': NaN or inf at frame 5"),
        (["--predictions", str(single)], f"{single}: expected an .npz archive"),
        (["--predictions", str(junk)], f"{junk}: not a readable .npz file"),
        (["--predictions", str(tmp_path / "none.npz")], f"{tmp_path / 'none.npz'}: predictions file not found"),
        (["--data", str(bad_split)], f"{bad_split}: dataset 'points_num': expected an integer in [0, 512], "
                                     f"got 1.5 at frame 3"),
    ]
    for extra, message in cases:
        argv = ["export", "--data", str(path), "--out", str(out), "--body", str(body_path), *extra]
        assert main(argv) == 2, extra
        err = capsys.readouterr().err
        assert err.startswith(f"lidarcap: error: {message}") and err.count("\n") == 1, (extra, err)
        assert not out.exists()
