# The paper's Tables 2-3 as config variants of one training config.
#   lidarcap study ablation --config configs/study/ablation.yaml
name: ablation
out: runs/study-ablation
data: {simulate: configs/simulate/demo_source.yaml}
train: configs/train/tiny.yaml
variants:
  "P++ / ST-GCN (full)": {epochs: 25}
  "P++ w/o ST-GCN (GRU only)": {epochs: 25, model.temporal: gru_only}
  "P++ / ST-GCN w/o SMPL-joint loss": {epochs: 25, loss.smpl_joint_loss: false}
  "PointNet / ST-GCN": {epochs: 25, model.encoder: pointnet}
