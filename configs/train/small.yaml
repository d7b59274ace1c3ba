# A small LiDARCap between tiny.yaml and paper.yaml, for two CPU cores: the paper's
# relative structure scaled to person crops of 30-450 points. As in the paper, the first
# set abstraction takes half the input points as centres and the second a quarter, with
# nsample = N / 8 neighbours (the paper: 512 points, 256 / 128 centres, 32 neighbours;
# here 128 points, 64 / 32 centres, 16 neighbours) and the paper's radii (0.2 / 0.4 m);
# the encoder MLPs at half the paper's width (a 512-d frame feature), a 256-unit biGRU and
# the paper's ST-GCN channels (256 / 128 / 64, a small share of the cost).
# data.train / data.val: the splits of `lidarcap simulate --config
# configs/simulate/quick.yaml --out runs/quick` (the pipeline and the studies set their own).
data:
  train: [runs/quick/lidarcap_train.hdf5]
  val: [runs/quick/lidarcap_test.hdf5]
  normalize: trans
  view: bearing             # see tiny.yaml
  num_points: 128
  augment:
    enabled: true
    rotate_z_deg: 15.0
    scale: [0.95, 1.05]
    dropout_max: 0.2
    dropout_min_keep: 40
    jitter_sigma: 0.005
    jitter_clip: 0.02
model:
  sa1: {npoint: 64, radius: 0.2, nsample: 16, mlp: [32, 32, 64]}
  sa2: {npoint: 32, radius: 0.4, nsample: 16, mlp: [64, 64, 128]}
  global_mlp: [128, 256, 512]
  gru_hidden: 256
  gru_layers: 2
  dropout: 0.2
  stgcn_channels: [256, 128, 64]
  stgcn_dropout: 0.2
optim:
  lr: 1.0e-3
  plateau_factor: 0.7
  plateau_threshold: 0.02
batch_size: 8
eval_batch_size: 16
epochs: 25
seed: 0
device: auto
threads: 1                  # see tiny.yaml
body: free
checkpoint_dir: runs/train/small
best_on: val_mpjpe
