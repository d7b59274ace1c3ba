"""train.body_layer: the joints-only body layer agrees with the full bodies."""

import numpy as np
import torch

from motions.body import load_body_model
from tests.train_fixtures import stick_body
from train.body_layer import SkeletonJoints
from train.rotations import pose_to_rotmats


def test_matches_numpy_and_torch_bodies(tmp_path):
    rs = np.random.default_rng(0)
    pose = rs.normal(0, 0.6, (5, 72))
    for body in (stick_body(tmp_path)[0], load_body_model("free")):
        rot = pose_to_rotmats(torch.as_tensor(pose, dtype=torch.float32))
        verts, _ = SkeletonJoints(body)(rot)
        _, joints = SkeletonJoints(body)(rot)
        assert verts is None
        np.testing.assert_allclose(joints.numpy(), body.forward(pose).joints, atol=2e-5)
        _, full = body.torch_module()(rot)
        np.testing.assert_allclose(joints.numpy(), full.numpy(), atol=2e-6)


def test_gradients_match_the_full_body(tmp_path):
    body = stick_body(tmp_path)[0]
    rot = pose_to_rotmats(torch.randn(3, 72, dtype=torch.float32) * 0.5).requires_grad_(True)
    w = torch.randn(3, 24, 3)
    (SkeletonJoints(body)(rot)[1] * w).sum().backward()
    g1, rot.grad = rot.grad.clone(), None
    (body.torch_module()(rot)[1] * w).sum().backward()
    np.testing.assert_allclose(g1.numpy(), rot.grad.numpy(), atol=1e-5)
