"""The dataset layout contract: the 512-point rule, round trips, bad files."""

import h5py
import numpy as np
import pytest

from common.errors import InputError
from common import layout
from common.layout import (Ragged, SplitWriter, check_sequence_name, fix_points_num, frame_points, pad_to_windows, read_split, unfix_points,
                             write_split)


def _frames(n, rng):
    return dict(pose=rng.normal(size=(n, 72)), shape=np.zeros((n, 10)), trans=rng.normal(size=(n, 3)),
                point_clouds=rng.normal(size=(n, 512, 3)), points_num=np.full(n, 512.0),
                full_joints=rng.normal(size=(n, 24, 3)))


def test_fix_points_repeats_each_point_then_tops_up():
    pts = np.arange(3 * 200, dtype=float).reshape(200, 3)
    out = fix_points_num(pts, np.random.default_rng(0))
    # ⌊512/200⌋ = 2 consecutive copies of each point, then the first 112 rows of that array.
    expect = np.concatenate([np.repeat(pts, 2, axis=0), np.repeat(pts, 2, axis=0)[:112]])
    np.testing.assert_array_equal(out, expect)
    assert out.shape == (512, 3)


def test_fix_points_drops_nan_and_samples_with_replacement():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(700, 3))
    pts[5] = np.nan
    out = fix_points_num(pts, np.random.default_rng(2))
    assert out.shape == (512, 3) and not np.isnan(out).any()
    idx = np.random.default_rng(2).choice(699, 512, replace=True)
    np.testing.assert_array_equal(out, np.delete(pts, 5, axis=0)[idx])
    with pytest.raises(InputError, match="no points"):
        fix_points_num(np.full((2, 3), np.nan), rng)


def test_pad_to_windows_repeats_last_frame():
    np.testing.assert_array_equal(pad_to_windows(18, 16)[16:], [16, 17] + [17] * 14)
    assert len(pad_to_windows(32, 16)) == 32


def test_round_trip_and_official_reader_view(tmp_path):
    rng = np.random.default_rng(3)
    frames = _frames(5, rng)
    frames["distance"] = rng.uniform(12, 28, 5)
    raw = [rng.normal(size=(k, 3)) for k in (3, 0, 7, 1, 2)]
    path = write_split(tmp_path / "lidarcap_train.hdf5", frames, ragged={"raw_points": raw}, attrs={"sensor": "x"})
    back = read_split(path, list(frames) + ["raw_points"])
    for k in frames:
        np.testing.assert_array_equal(back[k], frames[k])
    for a, b in zip(back["raw_points"], raw):
        np.testing.assert_array_equal(a, b)
    with h5py.File(path) as h5:  # what the official TemporalDataset asserts
        assert h5["pose"][0].shape == (72,) and h5["point_clouds"].dtype == np.float64
    assert not list(tmp_path.glob("*.part"))


def test_bad_files_get_clear_errors(tmp_path):
    rng = np.random.default_rng(4)
    frames = _frames(3, rng)
    frames["pose"][1, 4] = np.nan
    with pytest.raises(InputError, match="'pose'.*NaN.*frame 1"):
        write_split(tmp_path / "a.hdf5", frames)
    assert not (tmp_path / "a.hdf5").exists()
    frames = _frames(3, rng)
    frames["point_clouds"] = frames["point_clouds"][:, :100]
    with pytest.raises(InputError, match="point_clouds.*expected shape"):
        write_split(tmp_path / "b.hdf5", frames)
    good = write_split(tmp_path / "c.hdf5", _frames(3, rng))
    data = good.read_bytes()
    (tmp_path / "short.hdf5").write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError, match="short.hdf5"):
        read_split(tmp_path / "short.hdf5")
    with h5py.File(tmp_path / "nolabel.hdf5", "w") as h5:
        h5["pose"] = np.zeros((2, 72))
    with pytest.raises(InputError, match="'shape' is missing"):
        read_split(tmp_path / "nolabel.hdf5")


def test_unfix_recovers_raw_points_below_512():
    rng = np.random.default_rng(5)
    for n in (1, 7, 30, 200, 511):
        raw = rng.normal(size=(n, 3))
        np.testing.assert_array_equal(unfix_points(fix_points_num(raw, rng), n), raw)
    big = fix_points_num(rng.normal(size=(900, 3)), rng)
    assert unfix_points(big, 512) is None and frame_points(big, 512) is big
    assert unfix_points(rng.normal(size=(512, 3)), 40) is None  # not made by the rule


def _block(n, rng, offset):
    frames = _frames(n, rng)
    frames.update(seq_id=np.full(n, offset), frame_id=np.arange(n) + offset, is_pad=rng.random(n) < 0.3,
                  distance=rng.uniform(12, 28, n))
    ragged = {"raw_points": [rng.normal(size=(k, 3)) for k in rng.integers(0, 6, n)]}
    ragged["raw_ring"] = [rng.integers(0, 128, len(p)) for p in ragged["raw_points"]]
    return frames, ragged


@pytest.mark.parametrize("flush_bytes", [1, 200_000, layout.FLUSH_BYTES])
def test_split_writer_blocks_equal_numpy_concatenation(tmp_path, monkeypatch, flush_bytes):
    # Written block by block, a few blocks at a time, or all at the end.
    monkeypatch.setattr(layout, "FLUSH_BYTES", flush_bytes)
    rng = np.random.default_rng(6)
    blocks = [_block(n, rng, i) for i, n in enumerate((7, 0, 1, 40, 3))]
    blocks[2] = (blocks[2][0], {k: Ragged.from_rows(v, (3,) if k == "raw_points" else (), float, k)
                                for k, v in blocks[2][1].items()})
    path = tmp_path / "s.hdf5"
    poses = [f["pose"].copy() for f, _ in blocks]
    with SplitWriter(path, {"sensor": "x"}) as w:
        for frames, ragged in blocks:
            w.append(frames, ragged)
            # The writer keeps copies: the caller may reuse its arrays at once.
            frames["pose"][:] = np.nan
        w.attrs["sequences"] = "[1, 2]"   # known only at the end
    for (frames, _), pose in zip(blocks, poses):
        frames["pose"] = pose
    assert w.rows == 51 and not list(tmp_path.glob("*.part"))
    with h5py.File(path) as h5:   # the official reader's view: flat float64 rows
        for key in ("pose", "shape", "trans", "point_clouds", "points_num", "full_joints", "distance"):
            assert h5[key].dtype == np.float64
            np.testing.assert_array_equal(h5[key][:], np.concatenate([f[key] for f, _ in blocks]))
        for key, dtype in (("seq_id", np.int64), ("frame_id", np.int64), ("is_pad", np.bool_)):
            assert h5[key].dtype == dtype
            np.testing.assert_array_equal(h5[key][:], np.concatenate([f[key] for f, _ in blocks]))
        rows = [r for _, rg in blocks for r in rg["raw_points"]]
        np.testing.assert_array_equal(h5["raw_points"][:], np.concatenate(rows))
        lengths = [len(r) for r in rows]
        np.testing.assert_array_equal(h5["raw_points_offsets"][:], np.concatenate([[0], np.cumsum(lengths)]))
        assert h5["raw_ring"].dtype == np.int32 and h5["raw_points_offsets"].dtype == np.int64
        assert dict(h5.attrs) == {"sensor": "x", "sequences": "[1, 2]"}
    back = read_split(path, ["pose", "raw_ring"])
    assert back["pose"].shape == (51, 72)
    for got, want in zip(back["raw_ring"], [r for _, rg in blocks for r in rg["raw_ring"]]):
        np.testing.assert_array_equal(got, want)


def test_split_writer_leaves_nothing_on_failure(tmp_path):
    rng = np.random.default_rng(7)
    path = tmp_path / "s.hdf5"
    with pytest.raises(RuntimeError, match="boom"):
        with SplitWriter(path) as w:
            w.append(*_block(5, rng, 0))
            raise RuntimeError("boom")
    assert not path.exists() and not list(tmp_path.iterdir())
    # An existing file is replaced only by a complete one.
    path.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with SplitWriter(path) as w:
            w.append(*_block(5, rng, 0))
            raise KeyboardInterrupt
    assert path.read_bytes() == b"old" and len(list(tmp_path.iterdir())) == 1
    with pytest.raises(InputError, match="s.hdf5: no frames"):
        with SplitWriter(path):
            pass
    assert path.read_bytes() == b"old"


def test_split_writer_validates_each_block(tmp_path):
    rng = np.random.default_rng(8)
    path = tmp_path / "v.hdf5"
    first, first_ragged = _block(4, rng, 0)
    with SplitWriter(path) as w:
        w.append(first, first_ragged)
        bad, ragged = _block(3, rng, 1)
        bad["trans"][2, 1] = np.inf
        # The frame index counts from the start of the file.
        with pytest.raises(InputError, match=r"v.hdf5: dataset 'trans': NaN or inf at frame 6"):
            w.append(bad, ragged)
        bad, ragged = _block(3, rng, 1)
        bad["full_joints"] = bad["full_joints"][:, :17]
        with pytest.raises(InputError, match=r"v.hdf5: dataset 'full_joints': expected shape \(3, 24, 3\)"):
            w.append(bad, ragged)
        bad, ragged = _block(3, rng, 1)
        bad["colour"] = np.zeros(3)
        with pytest.raises(InputError, match=r"v.hdf5: unknown dataset\(s\) \['colour'\]"):
            w.append(bad, ragged)
        bad, ragged = _block(3, rng, 1)
        with pytest.raises(InputError, match="v.hdf5: unknown ragged dataset 'raw_rgb'"):
            w.append(bad, {"raw_rgb": ragged["raw_points"]})
        with pytest.raises(InputError, match="v.hdf5: ragged dataset 'raw_points': 2 frames, expected 3"):
            w.append(bad, {"raw_points": ragged["raw_points"][:2], "raw_ring": ragged["raw_ring"]})
        del bad["distance"]
        with pytest.raises(InputError, match="v.hdf5: a block with datasets.*the first block had"):
            w.append(bad, ragged)
    # Rejected blocks were checked before anything was written: the file holds the first block only.
    back = read_split(path, ["pose", "trans", "distance", "raw_points"])
    np.testing.assert_array_equal(back["trans"], first["trans"])
    np.testing.assert_array_equal(back["distance"], first["distance"])
    assert [len(r) for r in back["raw_points"]] == [len(r) for r in first_ragged["raw_points"]]


def test_split_writer_fails_cleanly_when_the_disk_fills(tmp_path):
    """On a full disk (a 256 KiB tmpfs) the writer raises one OSError naming its file, leaves
    nothing behind, and the process exits normally. Before: HDF5 failed again while closing
    the file and the interpreter segfaulted at exit."""
    import subprocess
    import sys
    from pathlib import Path
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)],
                      capture_output=True).returncode != 0:
        pytest.skip("mounting a tmpfs needs root; tests/lidarcap/test_cli_errors.py covers ENOSPC by monkeypatching")
    script = """
import errno, sys
import numpy as np
from common.layout import SplitWriter
rng = np.random.default_rng(0)
n = 40
frames = dict(pose=rng.normal(size=(n, 72)), shape=np.zeros((n, 10)), trans=rng.normal(size=(n, 3)),
              point_clouds=rng.normal(size=(n, 512, 3)), points_num=np.full(n, 512.0),
              full_joints=rng.normal(size=(n, 24, 3)))
try:
    with SplitWriter(sys.argv[1]) as w:
        for _ in range(10):
            w.append(frames)
except OSError as exc:
    print(errno.errorcode[exc.errno], exc.filename)
"""
    path = disk / "s.hdf5"
    try:
        run = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True,
                             timeout=60, cwd=Path(__file__).resolve().parents[2])
        assert run.returncode == 0, run.stderr   # -11 before the fix
        assert run.stdout.split() == ["ENOSPC", str(path)]
        assert "Traceback" not in run.stderr and not list(disk.iterdir())
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_sequence_names_are_one_safe_path_component():
    for good in ("1", "184", "seq_01", "A-b", "x" * 64):
        assert check_sequence_name(good, "f") == good
    for bad in ("", ".", "..", "../x", "../../../../tmp/x", "a/b", "/abs", ".hidden", "-x", "x\n", "x y",
                "x" * 65, 3, None, ["1"]):
        with pytest.raises(InputError, match=r"chunk\.npz: field 'meta\.name': expected a sequence name"):
            check_sequence_name(bad, "chunk.npz: field 'meta.name'")


def test_point_labels_are_validated_on_write_and_read(tmp_path):
    rng = np.random.default_rng(8)
    frames = _frames(3, rng)
    frames["body_label"] = rng.integers(-1, 24, (3, 512)).astype(float)
    frames["boundary_label"] = rng.integers(0, 2, (3, 512)).astype(float)
    path = write_split(tmp_path / "ok.hdf5", frames)
    back = read_split(path, ["body_label", "boundary_label"])
    np.testing.assert_array_equal(back["body_label"], frames["body_label"])
    with h5py.File(path) as h5:   # float64 (F, 512), as the official dump stores labels
        assert h5["boundary_label"].dtype == np.float64 and h5["boundary_label"].shape == (3, 512)
    cases = [("body_label", (1, 7), 24.0, r"'body_label'.*24\.0 at frame 1, point 7.*0\.\.23 or -1"),
             ("body_label", (2, 0), 2.5, r"'body_label'.*2\.5 at frame 2, point 0"),
             ("body_label", (0, 3), -2.0, r"'body_label'.*-2\.0 at frame 0"),
             ("boundary_label", (0, 9), 2.0, r"'boundary_label'.*2\.0 at frame 0, point 9.*0 or 1"),
             ("boundary_label", (1, 1), np.nan, r"'boundary_label'.*NaN or inf at frame 1")]
    for key, (f, p), value, message in cases:
        bad = {k: v.copy() for k, v in frames.items()}
        bad[key][f, p] = value
        with pytest.raises(InputError, match=message):
            write_split(tmp_path / "bad.hdf5", bad)
        assert not (tmp_path / "bad.hdf5").exists()
        # A file written by someone else is checked when it is read.
        with h5py.File(tmp_path / "foreign.hdf5", "w") as h5:
            for k, v in bad.items():
                h5[k] = v
        with pytest.raises(InputError, match="foreign.hdf5.*" + message):
            read_split(tmp_path / "foreign.hdf5", [key])
    # A block without frames (a sequence the simulator found empty) has nothing to check.
    with SplitWriter(tmp_path / "blocks.hdf5") as writer:
        writer.append({k: v[:0] for k, v in frames.items()})
        writer.append(frames)
    short = {k: v.copy() for k, v in frames.items()}
    short["body_label"] = short["body_label"][:, :100]
    with pytest.raises(InputError, match=r"'body_label': expected shape \(3, 512\)"):
        write_split(tmp_path / "bad.hdf5", short)


def _reference_rows(rows, frames):
    return [rows[i] for i in frames]


def test_ragged_gathers_joins_and_indexes_like_lists_of_frames():
    rng = np.random.default_rng(12)
    rows = [rng.normal(size=(int(k), 3)) for k in rng.integers(0, 5, 9)]
    r = Ragged.from_rows(rows, (3,), np.float64, "x")
    assert len(r) == 9 and r.flat.shape == (sum(map(len, rows)), 3) and r.offsets[0] == 0
    np.testing.assert_array_equal(r.lengths(), [len(x) for x in rows])
    for got, want in zip(r, rows):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(r[-1], rows[-1])
    with pytest.raises(IndexError):
        r[9]
    # Padding repeats the last frame; any gather order and repeats work.
    for frames in (np.minimum(np.arange(16), 8), np.array([3, 3, 0, 8, 1]), np.zeros(0, int)):
        got = r.take(frames)
        want = _reference_rows(rows, frames)
        assert len(got) == len(want) and got.offsets[-1] == len(got.flat)
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
    parts = [r, Ragged.from_rows([], (3,), np.float64, "x"), r.take([2, 0])]
    joined = Ragged.join(parts)
    want = rows + [rows[2], rows[0]]
    assert len(joined) == len(want)
    for a, b in zip(joined, want):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(InputError, match=r"crops: frame 1 has 4 values, not rows of shape \(3,\)"):
        Ragged.from_rows([np.zeros(3), np.zeros(4)], (3,), np.float64, "crops")


def test_split_writer_bytes_depend_on_the_blocks_alone(tmp_path):
    rng = np.random.default_rng(13)
    blocks = [_block(n, rng, i) for i, n in enumerate((30, 5, 60))]
    digests = set()
    for name in ("a.hdf5", "b.hdf5"):
        with SplitWriter(tmp_path / name, {"sensor": "x"}) as w:
            for frames, ragged in blocks:
                w.append(frames, ragged)
        digests.add((tmp_path / name).read_bytes())
    assert len(digests) == 1
