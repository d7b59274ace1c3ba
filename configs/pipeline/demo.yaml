# `make demo`: the main job on embedded defaults only (free body, built-in motions, OS1-128),
# in about ten minutes on two CPU cores. Pretrain on the OS1-128 domain, then fine-tune on
# 25 % of a held-out domain (OS1-64, more noise, other subjects and motions) and compare
# against the same labels from scratch. The report lands in runs/demo/report/report.md.
name: demo
out: runs/demo
source: {simulate: configs/simulate/demo_source.yaml}
target: {simulate: configs/simulate/demo_target.yaml}
pretrain: configs/train/tiny.yaml
# Stages train without a validation split (the test split must not pick the checkpoint),
# so best.pt is the lowest training loss: best_on: val_loss says so (tiny.yaml's val_mpjpe
# would be refused).
pretrain_overrides: {epochs: 25, best_on: val_loss}
finetune:
  fraction: 0.25
  freeze_encoder: false
  scratch: true
  # Fine-tuning at the paper's lr 1e-4 (measured on the demo's target: 126 mm; at the
  # pretraining lr of 1.5e-3 it scored 141 mm, worse than zero-shot); scratch trains at
  # the pretraining lr.
  overrides: {epochs: 20, optim.lr: 1.0e-4}
  scratch_overrides: {optim.lr: 1.5e-3}
examples: 4
workers: 2
