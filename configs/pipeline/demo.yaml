# `make demo`: the main job on embedded defaults only (free body, built-in motions, Ouster
# presets), in about six minutes on two CPU cores (6 min 4 s and 6 min 38 s measured on a
# shared machine).
# Pretrain on the LiDARHuman26M-like domain (OS2-128 beam table at 2048 columns, 174 points
# per person; docs/realism.md), then fine-tune on 25 % of a held-out domain (OS1-64, 28
# points per person, more noise, other subjects and motions) and compare against the same
# labels from scratch. The report lands in runs/demo/report/report.md.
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
  # Fine-tuning at the paper's lr 1e-4 (measured on the demo's target: 137 mm; at the
  # pretraining lr of 1.5e-3 it scored 163 mm; zero-shot 181 mm); scratch trains at the
  # pretraining lr.
  overrides: {epochs: 20, optim.lr: 1.0e-4}
  scratch_overrides: {optim.lr: 1.5e-3}
examples: 4
workers: 2
# Beside the results: the tiny size fits the demo's ten minutes, and at that size the
# paper's ablations rank otherwise (configs/study/scaling.yaml; docs/studies.md).
note: >-
  This demo trains configs/train/tiny.yaml, sized for two CPU cores in minutes. At that size
  the paper's ablation ordering does not hold (simpler variants match or beat the full model;
  docs/studies.md, "The ablation ordering"), so these numbers show the workflow and the value
  of synthetic pretraining, not the paper's ranking of its methods. At the small size
  (configs/study/ablation.yaml) the ST-GCN head and the SMPL-joint loss rank as in the paper,
  and over two seeds the full model has the lowest MPJPE.
