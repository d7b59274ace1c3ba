"""The dataset layout contract: the 512-point rule, round trips, bad files."""

import h5py
import numpy as np
import pytest

from lidarcap.errors import InputError
from simulate.layout import fix_points_num, frame_points, pad_to_windows, read_split, unfix_points, write_split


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
