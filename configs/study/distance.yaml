# Points and error against distance (the paper's distance figure).
#   lidarcap study distance --config configs/study/distance.yaml
name: distance
out: runs/study-distance
data:
  simulate: configs/simulate/demo_source.yaml
  # Uniform distances fill every bin (the paper's table leaves the ends nearly empty).
  overrides: {scene.placement.distance: uniform}
train: configs/train/tiny.yaml
# Stages train without a validation split (the test split must not pick the checkpoint),
# so best.pt is the lowest training loss: best_on: val_loss says so (tiny.yaml's val_mpjpe
# would be refused).
train_overrides: {epochs: 25, best_on: val_loss}
