# The ST-GCN's graph partition, official (the official Graph at max_hop = 1: root,
# centripetal, centrifugal by hop distance to the centre) against true depth (split by
# tree depth), at the tiny size with two seeds (docs/studies.md, "The ablation ordering").
#   lidarcap study ablation --config configs/study/partition.yaml --executor ray --ray-cpus 2
name: partition
out: runs/study-partition
data: {simulate: configs/simulate/demo_source.yaml}
train: configs/train/tiny.yaml
train_overrides: {epochs: 20, best_on: val_loss}
seeds: [0, 1]
variants:
  "P++ / ST-GCN, official partition": {}
  "P++ / ST-GCN, true-depth partition": {model.graph_partition: true_depth}
