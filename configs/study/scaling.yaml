# The ablation variants (configs/study/ablation.yaml) over two model sizes, three shares of
# the training data and two seeds: where the paper's ordering holds or flips, and how the
# gaps move with data (docs/studies.md, "The ablation ordering"). 48 trainings; with
# --executor ray --ray-cpus 2 about 35 min on two cores.
#   lidarcap study ablation --config configs/study/scaling.yaml --executor ray --ray-cpus 2
name: scaling
out: runs/study-scaling
data: {simulate: configs/simulate/demo_source.yaml}
train: {micro: configs/train/micro.yaml, tiny: configs/train/tiny.yaml}
train_overrides: {epochs: 20, best_on: val_loss}
fractions: [0.25, 0.5, 1.0]
seeds: [0, 1]
variants:
  "P++ / ST-GCN (full)": {}
  "P++ w/o ST-GCN (GRU only)": {model.temporal: gru_only}
  "P++ / ST-GCN w/o SMPL-joint loss": {loss.smpl_joint_loss: false}
  "PointNet / ST-GCN": {model.encoder: pointnet}
