# The paper's Tables 2-3 as config variants of one training config, at the small size
# (configs/train/small.yaml: the paper's relative structure, the paper's ST-GCN widths) on
# the demo's LiDARHuman26M-like source. With both cores (--executor ray --ray-cpus 2) it
# runs in about 25 minutes. At this size the full model beats the GRU-only head and the
# model without the SMPL-joint loss in both seeds tried, as in the paper; plain PointNet
# beat it with seed 0 and lost with seed 1 (docs/studies.md, "The ablation ordering";
# configs/study/scaling.yaml sweeps sizes).
#   lidarcap study ablation --config configs/study/ablation.yaml --executor ray --ray-cpus 2
name: ablation
out: runs/study-ablation
data: {simulate: configs/simulate/demo_source.yaml}
train: configs/train/small.yaml
# Stages train without a validation split (the test split must not pick the checkpoint),
# so best.pt is the lowest training loss: best_on: val_loss says so (small.yaml's val_mpjpe
# would be refused).
train_overrides: {epochs: 20, best_on: val_loss}
variants:
  "P++ / ST-GCN (full)": {}
  "P++ w/o ST-GCN (GRU only)": {model.temporal: gru_only}
  "P++ / ST-GCN w/o SMPL-joint loss": {loss.smpl_joint_loss: false}
  # PointNet at this size's widths: the first layers of sa1's MLP, out to the same 512-d
  # frame feature as PointNet++ (the default pointnet_mlp, [64, 128, 1024], is the paper
  # size's: a wider encoder and twice the feature, which would not compare encoders).
  "PointNet / ST-GCN": {model.encoder: pointnet, model.pointnet_mlp: [32, 64, 512]}
