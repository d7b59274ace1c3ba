"""The differentiable torch twin of `motions.lbs` for training.

Accepts axis-angle (B, 72) or rotation matrices (B, 24, 3, 3), as the LiDARCap
body layer does, and returns vertices and posed skeleton joints.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from motions.rotations_torch import axis_angle_to_matrix
from motions.smpl_file import SMPLData


class TorchBody(nn.Module):
    def __init__(self, data: SMPLData, dtype: torch.dtype = torch.float32):
        super().__init__()
        f = lambda a: torch.as_tensor(a, dtype=dtype)  # noqa: E731
        V = data.num_vertices
        self.register_buffer("v_template", f(data.v_template))
        self.register_buffer("shapedirs", f(data.shapedirs.reshape(V * 3, -1)))
        self.has_posedirs = bool((data.posedirs != 0).any())
        if self.has_posedirs:
            self.register_buffer("posedirs", f(data.posedirs.reshape(V * 3, -1).T))
        self.register_buffer("J_regressor", f(data.J_regressor))
        # Rest joints are linear in β: J(β) = 𝒥T̄ + (𝒥S)β, so the regressor never meets the mesh.
        self.register_buffer("J_template", f(data.J_regressor @ data.v_template))
        self.register_buffer("J_shapedirs", f(np.einsum("jv,vcb->jcb", data.J_regressor, data.shapedirs)
                                              .reshape(-1, data.num_betas)))
        self.register_buffer("weights", f(data.weights))
        self.register_buffer("faces", torch.as_tensor(data.faces, dtype=torch.long))
        self.parents = [int(p) for p in data.parents]
        self.num_betas = data.num_betas

    def forward(self, pose: torch.Tensor, betas: torch.Tensor | None = None,
                trans: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        if pose.dim() == 2:
            rotmats = axis_angle_to_matrix(pose.reshape(pose.shape[0], -1, 3))
        elif pose.dim() == 4:
            rotmats = pose
        else:
            raise ValueError(f"pose: expected (B, 72) axis-angle or (B, 24, 3, 3) matrices, got {tuple(pose.shape)}")
        rotmats = rotmats.to(self.v_template.dtype)
        Bn = rotmats.shape[0]
        V = self.v_template.shape[0]
        J = self.J_template.shape[0]
        if betas is None:
            v_shaped = self.v_template.expand(Bn, V, 3)
            rest = self.J_template.expand(Bn, J, 3)
        else:
            betas = betas.to(self.v_template.dtype)
            if betas.dim() == 1:
                betas = betas.expand(Bn, -1)
            nb = betas.shape[-1]
            v_shaped = self.v_template + (betas @ self.shapedirs[:, :nb].T).reshape(Bn, V, 3)
            rest = self.J_template + (betas @ self.J_shapedirs[:, :nb].T).reshape(Bn, J, 3)
        if self.has_posedirs:
            eye = torch.eye(3, dtype=rotmats.dtype, device=rotmats.device)
            feat = (rotmats[:, 1:] - eye).reshape(Bn, -1)
            v_posed = v_shaped + (feat @ self.posedirs).reshape(Bn, V, 3)
        else:
            v_posed = v_shaped
        rel = torch.cat([rest[:, :1], rest[:, 1:] - rest[:, self.parents[1:]]], dim=1)
        # World rotations and joint positions along the chain (list keeps autograd simple).
        Rw = [rotmats[:, 0]]
        tw = [rel[:, 0]]
        for j in range(1, J):
            p = self.parents[j]
            Rw.append(Rw[p] @ rotmats[:, j])
            tw.append(tw[p] + (Rw[p] @ rel[:, j, :, None])[..., 0])
        Rw = torch.stack(Rw, dim=1)
        tw = torch.stack(tw, dim=1)
        t_skin = tw - (Rw @ rest[..., None])[..., 0]
        A = torch.cat([Rw, t_skin[..., None]], dim=-1).reshape(Bn, J, 12)
        # One GEMM for all frames, (B·12, J) @ (J, V), vertex-last so the affine map below is
        # elementwise; batched 3×3 products over every vertex are far slower on CPU.
        blend = (A.transpose(1, 2).reshape(Bn * 12, J) @ self.weights.T).reshape(Bn, 3, 4, V)
        x, y, z = v_posed.unbind(-1)
        verts = torch.stack([blend[:, r, 0] * x + blend[:, r, 1] * y + blend[:, r, 2] * z + blend[:, r, 3]
                             for r in range(3)], dim=-1)
        joints = tw
        if trans is not None:
            t = trans.to(verts.dtype).reshape(-1, 1, 3)
            verts = verts + t
            joints = joints + t
        return verts, joints
