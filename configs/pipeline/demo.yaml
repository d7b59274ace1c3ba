# `make demo`: the main job on embedded defaults only (free body, built-in motions, OS1-128),
# in about ten minutes on two CPU cores. Pretrain on the OS1-128 domain, then fine-tune on
# 25 % of a held-out domain (OS1-64, more noise, other subjects and motions) and compare
# against the same labels from scratch. The report lands in runs/demo/report/report.md.
name: demo
out: runs/demo
source: {simulate: configs/simulate/demo_source.yaml}
target: {simulate: configs/simulate/demo_target.yaml}
pretrain: configs/train/tiny.yaml
pretrain_overrides: {epochs: 25}
finetune:
  fraction: 0.25
  freeze_encoder: false
  scratch: true
  overrides: {epochs: 20}
examples: 4
workers: 2
