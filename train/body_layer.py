"""The body layer used in training: posed skeleton joints only.

LiDARCap's body layer only feeds its joints to the loss, yet the full torch body
(`BodyModel.torch_module()`) skins every vertex: for the 13,718-vertex free body
that was most of a small model's training step on CPU. This layer runs the same
kinematic chain on the rest joints at β = 0 and skins nothing, so it returns the
joints the full body returns (and that `full_joints` hold: SMPL(pose, β = 0)
joints without translation) at a fraction of the cost.
"""

from __future__ import annotations

import torch
from torch import nn

from motions.body import BodyModel


class SkeletonJoints(nn.Module):
    """`layer(rotmats (B, 24, 3, 3))` -> (None, joints (B, 24, 3)), the interface of the
    torch body with the vertices left out."""

    def __init__(self, body: BodyModel):
        super().__init__()
        rest = torch.as_tensor(body.rest_joints(), dtype=torch.float32)
        parents = [int(p) for p in body.parents]
        # Bone vectors in the rest pose: a child's offset from its parent (the root's from the origin).
        offsets = rest.clone()
        offsets[1:] = rest[1:] - rest[parents[1:]]
        self.register_buffer("offsets", offsets)
        self.parents = parents

    def forward(self, rotmats: torch.Tensor) -> tuple[None, torch.Tensor]:
        if rotmats.dim() != 4 or rotmats.shape[1:] != (len(self.parents), 3, 3):
            raise ValueError(f"SkeletonJoints: expected rotations (B, {len(self.parents)}, 3, 3), "
                             f"got {tuple(rotmats.shape)}")
        rotmats = rotmats.to(self.offsets.dtype)
        world = [rotmats[:, 0]]
        joints = [self.offsets[0].expand(rotmats.shape[0], 3)]
        for j in range(1, len(self.parents)):
            p = self.parents[j]
            joints.append(joints[p] + world[p] @ self.offsets[j])
            world.append(world[p] @ rotmats[:, j])
        return None, torch.stack(joints, dim=1)
