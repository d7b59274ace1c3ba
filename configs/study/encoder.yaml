# PointNet against PointNet++ at the tiny size, over the scaling study's data sizes and
# seeds, with PointNet at the paper's widths (the default pointnet_mlp [64, 128, 1024]: a
# wider encoder and a 1024-d frame feature against tiny's 256-d) and at tiny's own widths
# ([32, 64, 256]: sa1's first layers, the same 256-d feature). It shares the scaling
# study's stage cache (out), so the rows that study trained are read back; its report
# replaces the scaling study's in runs/study-scaling/report (rerunning scaling.yaml brings
# that one back from the cache in seconds).
#   lidarcap study ablation --config configs/study/encoder.yaml --executor ray --ray-cpus 2
name: encoder
out: runs/study-scaling
data: {simulate: configs/simulate/demo_source.yaml}
train: {tiny: configs/train/tiny.yaml}
train_overrides: {epochs: 20, best_on: val_loss}
fractions: [0.25, 0.5, 1.0]
seeds: [0, 1]
variants:
  "P++ / ST-GCN (full)": {}
  "PointNet / ST-GCN": {model.encoder: pointnet}
  "PointNet / ST-GCN, tiny widths": {model.encoder: pointnet, model.pointnet_mlp: [32, 64, 256]}
