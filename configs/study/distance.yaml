# Points and error against distance (the paper's distance figure).
#   lidarcap study distance --config configs/study/distance.yaml
name: distance
out: runs/study-distance
data:
  simulate: configs/simulate/demo_source.yaml
  # Uniform distances fill every bin (the paper's table leaves the ends nearly empty).
  overrides: {scene.placement.distance: uniform}
train: configs/train/tiny.yaml
train_overrides: {epochs: 25}
