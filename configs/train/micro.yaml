# tiny.yaml at half width (encoder MLPs, frame feature, biGRU and ST-GCN channels), the
# same points and groups: the smallest model size of the scaling study
# (configs/study/scaling.yaml). It still learns (see docs/studies.md), and costs about
# two thirds of tiny per epoch.
data:
  train: [runs/quick/lidarcap_train.hdf5]
  val: [runs/quick/lidarcap_test.hdf5]
  normalize: trans
  view: bearing             # see tiny.yaml
  num_points: 64
  augment:
    enabled: true
    rotate_z_deg: 15.0
    scale: [0.95, 1.05]
    dropout_max: 0.2
    dropout_min_keep: 40
    jitter_sigma: 0.005
    jitter_clip: 0.02
model:
  sa1: {npoint: 32, radius: 0.25, nsample: 8, mlp: [16, 16, 32]}
  sa2: {npoint: 16, radius: 0.5, nsample: 8, mlp: [32, 32, 64]}
  global_mlp: [64, 128]
  gru_hidden: 64
  gru_layers: 2
  dropout: 0.1
  stgcn_channels: [32, 16, 16]
  stgcn_dropout: 0.1
optim:
  lr: 1.5e-3
  plateau_factor: 0.7
  plateau_threshold: 0.02
batch_size: 8
eval_batch_size: 16
epochs: 50
seed: 0
device: auto
threads: 1                  # see tiny.yaml
body: free
checkpoint_dir: runs/train/micro
best_on: val_mpjpe
