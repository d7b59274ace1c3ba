# The paper's Tables 2-3 as config variants of one training config.
#   lidarcap study ablation --config configs/study/ablation.yaml
name: ablation
out: runs/study-ablation
data: {simulate: configs/simulate/demo_source.yaml}
train: configs/train/tiny.yaml
# Stages train without a validation split (the test split must not pick the checkpoint),
# so best.pt is the lowest training loss: best_on: val_loss says so (tiny.yaml's val_mpjpe
# would be refused).
train_overrides: {epochs: 25, best_on: val_loss}
variants:
  "P++ / ST-GCN (full)": {}
  "P++ w/o ST-GCN (GRU only)": {model.temporal: gru_only}
  "P++ / ST-GCN w/o SMPL-joint loss": {loss.smpl_joint_loss: false}
  "PointNet / ST-GCN": {model.encoder: pointnet}
