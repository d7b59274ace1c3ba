# The paper's ablations at the paper's size (configs/train/paper.yaml) on the
# LiDARHuman26M-like simulation, for a GPU machine: benchmarks/paper_gpu.py runs it and
# prints the training frames/s of each variant beside the table. Sized for one call of
# about 10 minutes on one H100 with 16 cores (120 of the simulation's 500 training
# sequences, 8 epochs); raise train.sequences and epochs for the full study.
name: ablation-paper
out: runs/study-ablation-paper
data:
  simulate: configs/simulate/lidarhuman26m.yaml
  overrides:
    train: {sequences: 120, frames: 320}
    test: {sequences: 24, frames: 320}
    output: {release: false, raw: false, summary: true, summary_scans: 2}
workers: 16
train: configs/train/paper.yaml
train_overrides: {epochs: 8, best_on: val_loss}
variants:
  "P++ / ST-GCN (full)": {}
  "P++ w/o ST-GCN (GRU only)": {model.temporal: gru_only}
  "P++ / ST-GCN w/o SMPL-joint loss": {loss.smpl_joint_loss: false}
  "PointNet / ST-GCN": {model.encoder: pointnet}
