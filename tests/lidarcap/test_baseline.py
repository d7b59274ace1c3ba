"""The pipeline's mean-pose baseline: a constant answer in the network's view, scored
like a model. Checked against poses built by hand from the split file."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lidarcap.runner import Dataset, baseline_evaluation, mean_pose
from tests.fixtures.training import stick_body, write_synthetic_split
from train.windows import DataConfig
from train.metrics import evaluate_poses


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    d = tmp_path_factory.mktemp("baseline")
    body, _ = stick_body(d)
    return body, write_synthetic_split(d / "s.hdf5", body, n_seq=3, seed=4)


def _file(path):
    with h5py.File(path, "r") as h5:
        return h5["pose"][()], h5["trans"][()], ~h5["is_pad"][()], h5["distance"][()]


def test_mean_pose_is_the_chordal_mean_of_the_real_frames(split):
    _, path = split
    pose, _, real, _ = _file(path)
    mats = Rotation.from_rotvec(pose[real].reshape(-1, 3)).as_matrix().reshape(-1, 24, 3, 3)
    got = mean_pose((str(path),), DataConfig())
    for j in (0, 5, 17):
        # The chordal mean maximises the summed trace against every frame's rotation.
        best = np.trace(mats[:, j] @ got[j].T, axis1=-2, axis2=-1).sum()
        for dr in Rotation.random(20, random_state=j).as_matrix():
            near = Rotation.from_matrix(dr).as_rotvec() * 0.05
            other = Rotation.from_rotvec(near).as_matrix() @ got[j]
            assert np.trace(mats[:, j] @ other.T, axis1=-2, axis2=-1).sum() <= best + 1e-9


@pytest.mark.parametrize("view", ["sensor", "bearing"])
def test_constant_answer_scored_in_data_axes(split, view):
    body, path = split
    pose, trans, real, dist = _file(path)
    rot = Rotation.random(24, random_state=1).as_matrix()
    data = Dataset(name="d", train=(str(path),), test=(str(path),), key="k")
    got = baseline_evaluation("b", rot, data, body, DataConfig(view=view))["unpadded"]
    # By hand: the same pose every frame; with the bearing view its root turned by
    # each window's bearing (the azimuth of the window's mean trans).
    expect = np.tile(Rotation.from_matrix(rot).as_rotvec().reshape(1, 72), (len(pose), 1))
    if view == "bearing":
        for w in range(len(pose) // 16):
            m = trans[16 * w:16 * w + 16].mean(0)
            turn = Rotation.from_euler("z", np.arctan2(m[1], m[0]))
            expect[16 * w:16 * w + 16, :3] = (turn * Rotation.from_matrix(rot[0])).as_rotvec()
    want = evaluate_poses(expect[real], pose[real], body, distances=dist[real])
    for key in ("mpjpe", "pa_mpjpe", "pve", "pck_0.5"):
        assert got[key] == pytest.approx(want[key], rel=1e-4, abs=1e-3)
    if view == "bearing":
        plain = baseline_evaluation("b", rot, data, body, DataConfig())["unpadded"]
        assert abs(plain["mpjpe"] - got["mpjpe"]) > 1.0   # the turn changes the answer
