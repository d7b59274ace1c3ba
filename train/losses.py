"""The LiDARCap training loss (lidarcap.md §4).

loss = w_rot * MSE(rotmats, GT rotmats)
     + w_smpl_joints * MSE(body-layer joints, full_joints)
     + w_joints * MSE(stage-1 joints, full_joints),
each an element-wise mean (`nn.MSELoss`), all weights 1 in the official code.
`smpl_joint_loss: false` drops the body-layer term (the paper's Table 3 ablation).
"""

from __future__ import annotations

import dataclasses
from dataclasses import field

import torch
import torch.nn.functional as F

from common.config import rng
from common.errors import InputError
from train.rotations import pose_to_rotmats


@dataclasses.dataclass
class LossConfig:
    w_rot: float = field(default=1.0, metadata=rng(0.0, None))
    w_smpl_joints: float = field(default=1.0, metadata=rng(0.0, None))
    w_joints: float = field(default=1.0, metadata=rng(0.0, None))
    smpl_joint_loss: bool = True


def _target(batch: dict[str, torch.Tensor], *keys: str) -> torch.Tensor:
    for k in keys:
        if k in batch:
            return batch[k]
    raise InputError(f"loss: the batch has none of the keys {list(keys)} (has {sorted(batch)})")


def lidarcap_loss(cfg: LossConfig, out: dict[str, torch.Tensor],
                  batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total loss and its unweighted parts {'rot', 'smpl_joints', 'joints'}.

    `out` is the model output; `batch` holds ``rotmats`` (B, T, 24, 3, 3) or ``pose``
    (B, T, 72), and ``joints`` or ``full_joints`` (B, T, 24, 3).
    """
    gt_joints = _target(batch, "joints", "full_joints").to(out["rotmats"].dtype)
    if "rotmats" in batch:
        gt_rot = batch["rotmats"].to(out["rotmats"].dtype)
    else:
        gt_rot = pose_to_rotmats(_target(batch, "pose").to(out["rotmats"].dtype))
    parts = {"rot": F.mse_loss(out["rotmats"], gt_rot)}
    if cfg.smpl_joint_loss:
        if "joints" not in out:
            raise InputError("loss: smpl_joint_loss is on but the model output has no body-layer "
                             "'joints' (build the model with a body)")
        parts["smpl_joints"] = F.mse_loss(out["joints"], gt_joints)
    parts["joints"] = F.mse_loss(out["joints_stage1"], gt_joints)
    weights = {"rot": cfg.w_rot, "smpl_joints": cfg.w_smpl_joints, "joints": cfg.w_joints}
    total = sum(weights[k] * v for k, v in parts.items())
    return total, parts
