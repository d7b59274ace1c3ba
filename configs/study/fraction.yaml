# Value of synthetic data: scratch against pretrain + fine-tune at 1, 10 and 100 % of the
# target labels. Point `target` at real split files (e.g. from `lidarcap data prepare
# lidarhuman26m`) to run it on LiDARHuman26M: target: {train: [...], test: [...]}.
#   lidarcap study fraction --config configs/study/fraction.yaml
name: fraction
out: runs/study-fraction
source: {simulate: configs/simulate/demo_source.yaml}
target: {simulate: configs/simulate/demo_target.yaml}
train: configs/train/tiny.yaml
# Stages train without a validation split (the test split must not pick the checkpoint),
# so best.pt is the lowest training loss: best_on: val_loss says so (tiny.yaml's val_mpjpe
# would be refused).
train_overrides: {epochs: 25, best_on: val_loss, data.fraction_unit: window}
fractions: [0.01, 0.1, 1.0]
# Fine-tuning at lr 1e-4: at the pretraining lr of 1.5e-3 the demo's fine-tune scored worse
# than no fine-tuning at all.
finetune_overrides: {optim.lr: 1.0e-4}
