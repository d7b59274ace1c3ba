"""The model a training configuration describes: the network with its body layer.

Apart from `train.model` because it reads the whole `TrainConfig`, whose module
imports the network's own configuration from `train.model`.
"""

from __future__ import annotations

from torch import nn

from train.config import TrainConfig


def build_model(cfg: TrainConfig) -> nn.Module:
    from motions.body import load_body_model
    from train.body_layer import SkeletonJoints
    from train.model import LiDARCap

    body = load_body_model(cfg.body)
    # Skeleton joints need no vertices: skip the skinning. Regressed joints (the official
    # get_full_joints) are J_regressor @ posed vertices and need the whole body.
    layer = SkeletonJoints(body) if cfg.model.body_joints == "skeleton" else body.torch_module()
    return LiDARCap(cfg.model, layer)
