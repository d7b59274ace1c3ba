"""train.windows: windows, normalisation, augmentation consistency, label fraction, bad files."""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.config import ConfigError, from_dict
from common.errors import InputError
from common.layout import fix_points_num, write_split
from tests.fixtures.training import stick_body, write_synthetic_split
from train.windows import AugmentConfig, DataConfig, WindowDataset, distinct_mask


def _frames(n, rs, **extra):
    f = dict(pose=rs.normal(0, 0.3, (n, 72)), shape=np.zeros((n, 10)), trans=rs.normal(0, 5, (n, 3)),
             point_clouds=rs.normal(0, 0.5, (n, 512, 3)), points_num=np.full(n, 512.0),
             full_joints=rs.normal(0, 0.5, (n, 24, 3)))
    f.update(extra)
    return f


@pytest.fixture(scope="module")
def body_split(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    body, _ = stick_body(d)
    return body, write_synthetic_split(d / "synth.hdf5", body, n_seq=4, seed=3)


def test_trans_normalisation_and_rotmats(tmp_path):
    rs = np.random.default_rng(0)
    f = _frames(32, rs)
    path = write_split(tmp_path / "a.hdf5", f)
    ds = WindowDataset([path], DataConfig())
    assert len(ds) == 2
    item = ds[1]
    sl = slice(16, 32)
    np.testing.assert_allclose(item["points"].numpy(), f["point_clouds"][sl] - f["trans"][sl, None], atol=1e-5)
    ref = Rotation.from_rotvec(f["pose"][sl].reshape(-1, 3)).as_matrix().reshape(16, 24, 3, 3)
    np.testing.assert_allclose(item["rotmats"].numpy(), ref, atol=1e-6)
    np.testing.assert_allclose(item["joints"].numpy(), f["full_joints"][sl], atol=1e-6)
    assert item["valid"].all() and (item["seq_id"] == -1).all()


def test_centroid_uses_distinct_points(tmp_path):
    rs = np.random.default_rng(1)
    f = _frames(16, rs)
    raw = [rs.normal(0, 0.3, (k, 3)) + [20, 3, -4] for k in [37] * 8 + [700] * 8]
    clouds = np.stack([fix_points_num(p, rs) for p in raw])
    f["point_clouds"] = clouds
    path = write_split(tmp_path / "c.hdf5", f)
    x = WindowDataset([path], DataConfig(normalize="centroid"))[0]["points"].numpy()
    for t in range(16):
        # Few points: the distinct points are exactly the raw ones. Many: those sampled.
        uniq = raw[t] if t < 8 else np.unique(clouds[t], axis=0)
        np.testing.assert_allclose(x[t], clouds[t] - uniq.mean(0), atol=1e-5)
    # 37 points repeated unevenly (13 or 14 times): a plain row mean would be biased.
    assert np.abs(clouds[0].mean(0) - raw[0].mean(0)).max() > 1e-3


def test_distinct_mask_matches_numpy_unique():
    rs = np.random.default_rng(2)
    pts = np.stack([fix_points_num(rs.normal(size=(k, 3)), rs) for k in (1, 5, 200, 511, 900)])
    mask = distinct_mask(pts)
    for p, m in zip(pts, mask):
        _, first = np.unique(p, axis=0, return_index=True)
        assert set(np.flatnonzero(m)) == set(first)


def test_fewer_points_refixed_with_official_rule(tmp_path):
    rs = np.random.default_rng(3)
    f = _frames(16, rs)
    raw = [rs.normal(size=(k, 3)) for k in rs.integers(20, 300, 16)]
    f["point_clouds"] = np.stack([fix_points_num(p, rs) for p in raw])
    path = write_split(tmp_path / "n.hdf5", f)
    x = WindowDataset([path], DataConfig(num_points=64))[0]["points"].numpy() + f["trans"][:, None]
    for t, p in enumerate(raw):
        if len(p) < 64:   # deterministic branch: each point ⌊64/k⌋ times, then a top-up
            np.testing.assert_allclose(x[t], fix_points_num(p, rs, 64), atol=1e-5)
        else:             # sampled: every row is one of the frame's points
            d = np.linalg.norm(x[t][:, None] - p[None], axis=-1).min(1)
            assert x.shape[1] == 64 and d.max() < 1e-5


def _aug_only(**kw):
    base = dict(enabled=True, rotate_z_deg=0.0, scale=(1.0, 1.0), dropout_max=0.0, jitter_sigma=0.0)
    base.update(kw)
    return AugmentConfig(**base)


@pytest.mark.parametrize("normalize", ["trans", "centroid"])
def test_rotation_moves_points_and_labels_consistently(body_split, normalize):
    """Rotated labels must be what the body model gives for the rotated pose, and the
    rotated points what a scan of that pose would give."""
    body, path = body_split
    plain = WindowDataset([path], DataConfig(normalize=normalize), train=False)
    aug = WindowDataset([path], DataConfig(normalize=normalize, augment=_aug_only(rotate_z_deg=180.0)),
                        seed=5, train=True)
    a, b = plain[2], aug[2]
    # Posing the body with the augmented root orientation reproduces the augmented joints.
    joints = body.forward(b["pose"].numpy().astype(float)).joints
    np.testing.assert_allclose(b["joints"].numpy(), joints, atol=2e-5)
    R = b["rotmats"][0, 0].numpy() @ a["rotmats"][0, 0].numpy().T
    assert np.allclose(R[2], [0, 0, 1], atol=1e-5) and abs(R[0, 0]) < 0.999   # about z, not identity
    for t in range(16):  # one rotation for the whole window
        np.testing.assert_allclose(b["rotmats"][t, 0].numpy() @ a["rotmats"][t, 0].numpy().T, R, atol=1e-5)
    np.testing.assert_allclose(b["rotmats"][:, 1:].numpy(), a["rotmats"][:, 1:].numpy(), atol=1e-6)
    # Points: rotated about the pelvis (trans input) or about the origin (centred input).
    pelvis = a["joints"][:, :1].numpy() if normalize == "trans" else 0.0
    expect = (a["points"].numpy() - pelvis) @ R.T + pelvis
    np.testing.assert_allclose(b["points"].numpy(), expect, atol=2e-5)
    if normalize == "trans":
        # And they are a scan of the rotated body: each point near a rotated-body vertex.
        verts = body.forward(b["pose"].numpy().astype(float)).vertices
        d = np.linalg.norm(b["points"].numpy()[:, :, None] - verts[:, None], axis=-1).min(-1)
        assert d.max() < 0.06   # scan noise is 1 cm per axis; an unrotated body is off by decimetres


def test_scale_dropout_jitter(body_split):
    _, path = body_split
    plain = WindowDataset([path], DataConfig())[1]["points"].numpy()
    s = WindowDataset([path], DataConfig(augment=_aug_only(scale=(0.9, 1.1))), train=True)[1]["points"].numpy()
    ratio = s / plain
    assert 0.9 <= ratio.mean() <= 1.1 and np.allclose(ratio, ratio.flat[0], atol=1e-4)
    d = WindowDataset([path], DataConfig(augment=_aug_only(dropout_max=0.95, dropout_min_keep=480)),
                      seed=1, train=True)[1]["points"].numpy()
    for t in range(16):
        same = np.all(d[t] == plain[t], axis=1)
        replaced = ~same
        assert same.sum() >= 480   # never fewer than min_keep originals (replaced ones count as one)
        np.testing.assert_array_equal(d[t][replaced], np.broadcast_to(plain[t][0], d[t][replaced].shape))
    assert any(not np.all(d[t] == plain[t]) for t in range(16))
    j = WindowDataset([path], DataConfig(augment=_aug_only(jitter_sigma=0.01, jitter_clip=0.02)),
                      train=True)[1]["points"].numpy()
    noise = j - plain
    assert np.abs(noise).max() <= 0.02 + 1e-6 and 0.007 < noise.std() < 0.011


def test_augmentation_is_seeded_per_epoch(body_split):
    _, path = body_split
    cfg = DataConfig(augment=AugmentConfig(enabled=True))
    ds = WindowDataset([path], cfg, seed=7, train=True)
    e0 = ds[0]["points"]
    again = WindowDataset([path], cfg, seed=7, train=True)[0]["points"]
    assert (e0 == again).all()
    ds.set_epoch(1)
    assert not (ds[0]["points"] == e0).all()
    other = WindowDataset([path], cfg, seed=8, train=True)[0]["points"]
    assert not (other == e0).all()
    # Evaluation sets never augment.
    ev = WindowDataset([path], cfg, seed=7, train=False)
    np.testing.assert_array_equal(ev[0]["points"], WindowDataset([path], DataConfig())[0]["points"])


def test_label_fraction(tmp_path, body_split):
    body, _ = body_split
    path = write_synthetic_split(tmp_path / "f.hdf5", body, n_seq=10, seed=4, frames=(17, 40))
    full = WindowDataset([path], DataConfig(), train=True)
    with h5py.File(path) as h5:
        seq = h5["seq_id"][()]
    by_seq = {int(s): int((seq == s).sum()) // 16 for s in np.unique(seq)}
    assert len(full) == sum(by_seq.values())
    sub = WindowDataset([path], DataConfig(fraction=0.3), seed=2, train=True)
    kept = {int(s) for s in (sub[i]["seq_id"][0] for i in range(len(sub)))}
    assert len(kept) == 3 and len(sub) == sum(by_seq[s] for s in kept)   # whole sequences
    again = WindowDataset([path], DataConfig(fraction=0.3), seed=2, train=True)
    assert [int(w) for w in again.windows[:, 1]] == [int(w) for w in sub.windows[:, 1]]
    other = WindowDataset([path], DataConfig(fraction=0.3), seed=3, train=True)
    assert other.windows.tolist() != sub.windows.tolist()
    win = WindowDataset([path], DataConfig(fraction=0.25, fraction_unit="window"), seed=2, train=True)
    assert len(win) == round(0.25 * len(full))
    # The fraction never thins evaluation sets.
    assert len(WindowDataset([path], DataConfig(fraction=0.3), train=False)) == len(full)


def test_unlabelled_and_padded_frames(tmp_path):
    rs = np.random.default_rng(5)
    labels = np.ones(48, bool)
    labels[20] = False
    pad = np.zeros(48, bool)
    pad[40:] = True
    path = write_split(tmp_path / "u.hdf5", _frames(48, rs, has_labels=labels, is_pad=pad))
    ds = WindowDataset([path], DataConfig())
    assert ds.windows[:, 1].tolist() == [0, 32]
    assert ds[1]["valid"].numpy().tolist() == [True] * 8 + [False] * 8
    path2 = write_split(tmp_path / "none.hdf5", _frames(16, rs, has_labels=np.zeros(16, bool)))
    with pytest.raises(InputError, match="labelled"):
        WindowDataset([path2], DataConfig())


def test_bad_files(tmp_path):
    rs = np.random.default_rng(6)
    with pytest.raises(InputError, match="multiple of T = 16"):
        WindowDataset([write_split(tmp_path / "short.hdf5", _frames(20, rs))], DataConfig())
    garbage = tmp_path / "garbage.hdf5"
    garbage.write_bytes(b"not an hdf5 file" * 100)
    with pytest.raises(InputError, match="garbage.hdf5"):
        WindowDataset([garbage], DataConfig())
    good = write_split(tmp_path / "good.hdf5", _frames(64, rs))
    trunc = tmp_path / "trunc.hdf5"
    trunc.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(InputError, match="trunc.hdf5"):
        WindowDataset([trunc], DataConfig())
    f = _frames(16, rs)
    with h5py.File(tmp_path / "nan.hdf5", "w") as h5:
        for k, v in f.items():
            h5[k] = v
        h5["point_clouds"][3, 7, 1] = np.nan
    with pytest.raises(InputError, match="point_clouds.*NaN"):
        WindowDataset([tmp_path / "nan.hdf5"], DataConfig())
    with h5py.File(tmp_path / "shape.hdf5", "w") as h5:
        for k, v in f.items():
            h5[k] = v if k != "full_joints" else v[:, :23]
    with pytest.raises(InputError, match="full_joints"):
        WindowDataset([tmp_path / "shape.hdf5"], DataConfig())
    mixed = _frames(32, rs, seq_id=np.repeat([0, 1, 2], [10, 6, 16]))
    with pytest.raises(InputError, match="mixes sequences"):
        WindowDataset([write_split(tmp_path / "mixed.hdf5", mixed)], DataConfig())
    zero = _frames(16, rs, points_num=np.zeros(16))
    with pytest.raises(InputError, match="points_num"):
        WindowDataset([write_split(tmp_path / "zero.hdf5", zero)], DataConfig())
    with pytest.raises(InputError, match="not found"):
        WindowDataset([tmp_path / "missing.hdf5"], DataConfig())


@pytest.mark.parametrize("key,make,message", [
    ("pose", lambda h5, v: h5.create_group("pose"), "'pose': expected a dataset, found a group"),
    ("point_clouds", lambda h5, v: h5.create_group("point_clouds").create_dataset("x", data=v),
     "'point_clouds': expected a dataset, found a group"),
    ("pose", lambda h5, v: h5.create_dataset("pose", data=1.0),
     r"dataset 'pose': expected numbers with one row per frame, got shape \(\) of dtype float64"),
    ("points_num", lambda h5, v: h5.create_dataset("points_num", data=np.array([b"512"] * 16)),
     "dataset 'points_num': expected numbers.*dtype \\|S3"),
    ("is_pad", lambda h5, v: h5.create_group("is_pad"), "'is_pad': expected a dataset, found a group"),
    ("trans", lambda h5, v: h5.create_dataset("trans", data=v.astype(complex)),
     "dataset 'trans': expected numbers.*complex128"),
])
def test_entries_that_are_not_numeric_datasets(tmp_path, key, make, message):
    f = _frames(16, np.random.default_rng(7))
    path = tmp_path / "odd.hdf5"
    with h5py.File(path, "w") as h5:
        for k, v in f.items():
            if k != key:
                h5[k] = v
        make(h5, f.get(key, np.zeros(16)))
    with pytest.raises(InputError, match=f"odd.hdf5: {message}"):
        WindowDataset([path], DataConfig())


def test_config_validation():
    cfg = from_dict(DataConfig, {"train": ["a.hdf5"], "normalize": "centroid",
                                 "augment": {"enabled": True, "scale": [0.8, 1.2]}})
    assert cfg.augment.scale == (0.8, 1.2) and str(cfg.train[0]) == "a.hdf5"
    with pytest.raises(ConfigError, match="normalize"):
        from_dict(DataConfig, {"normalize": "pelvis"})
    with pytest.raises(ConfigError, match="scale"):
        from_dict(DataConfig, {"augment": {"scale": [1.2, 0.8]}})
    with pytest.raises(ConfigError, match="dropout_min_keep"):
        from_dict(DataConfig, {"num_points": 32, "augment": {"enabled": True}})
    assert dataclasses.asdict(DataConfig())["fraction"] == 1.0


def test_bearing_view_turns_window_so_sensor_lies_behind_minus_x(body_split):
    body, path = body_split
    plain = WindowDataset([path], DataConfig(), train=False)
    view = WindowDataset([path], DataConfig(view="bearing"), train=False)
    with h5py.File(path, "r") as h5:
        trans = h5["trans"][()]
    for w in (0, 3):
        a, b = plain[w], view[w]
        sl = slice(16 * w, 16 * w + 16)
        mean = trans[sl].mean(0)
        yaw = float(b["view_yaw"])
        assert np.isclose(yaw, np.arctan2(mean[1], mean[0]), atol=1e-6)
        assert float(a["view_yaw"]) == 0.0
        # The sensor (the origin of the data) seen from the person: straight along -x.
        c, s = np.cos(-yaw), np.sin(-yaw)
        to_sensor = -mean[:2]
        turned = np.array([c * to_sensor[0] - s * to_sensor[1], s * to_sensor[0] + c * to_sensor[1]])
        assert turned[0] < 0 and abs(turned[1]) < 1e-6 * np.linalg.norm(turned)
        # Labels stay a body: posing the turned root orientation gives the turned joints,
        # and the turned points lie on that posed body.
        pose = b["pose"].numpy().astype(float).copy()
        np.testing.assert_allclose(pose, a["pose"].numpy(), atol=1e-6)   # `pose` stays in data axes
        pose[:, :3] = Rotation.from_matrix(b["rotmats"][:, 0].numpy().astype(float)).as_rotvec()
        posed = body.forward(pose)
        np.testing.assert_allclose(b["joints"].numpy(), posed.joints, atol=2e-5)
        d = np.linalg.norm(b["points"].numpy()[:, :, None] - posed.vertices[:, None], axis=-1).min(-1)
        assert d.max() < 0.06


def test_predict_turns_outputs_back_to_data_axes(body_split):
    """An oracle that answers with the turned targets must come out of `predict` as the
    targets in the data's axes."""
    import torch

    from train.predict import predict

    _, path = body_split
    plain = WindowDataset([path], DataConfig(), train=False)
    view = WindowDataset([path], DataConfig(view="bearing"), train=False)
    answers = iter([view[i] for i in range(len(view))])

    class Oracle(torch.nn.Module):
        def forward(self, points):
            items = [next(answers) for _ in range(len(points))]
            for it, p in zip(items, points):
                assert torch.equal(it["points"], p)
            return {"rotmats": torch.stack([it["rotmats"] for it in items]),
                    "joints": torch.stack([it["joints"] for it in items])}

    outs = list(predict(Oracle(), view, 3, torch.device("cpu"), progress=False))
    rot = torch.cat([o["rotmats"] for o, _ in outs])
    joints = torch.cat([o["joints"] for o, _ in outs])
    want_rot = torch.stack([plain[i]["rotmats"] for i in range(len(plain))])
    want_joints = torch.stack([plain[i]["joints"] for i in range(len(plain))])
    torch.testing.assert_close(rot, want_rot, atol=2e-6, rtol=0)
    torch.testing.assert_close(joints, want_joints, atol=2e-6, rtol=0)
