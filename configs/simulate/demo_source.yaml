# The demo's pretraining domain: OS1-128 (1024 x 10 Hz), the free body, built-in motions,
# LiDARHuman26M's mounting heights and distance mix. 5760 train + 576 test frames: with
# 30 sequences instead of 120 the tiny model learned little more than the mean pose.
seed: 1
sensor: ouster-os1-128
noise: true
body: free
motions:
  kinds: [walking, jogging, waving, bowing, phoning, squatting, boxing, stretching]
  style:
    walking: {turning: [-30.0, 30.0]}
subjects: {count: 6, betas_std: 1.0}
train: {sequences: 120, frames: 48}
test: {sequences: 12, frames: 48}
scene:
  mount: {heights: [4.9, 5.7, 6.5], tilt_deg: [6.0, 10.0]}
  # Initial facing within ±90° of the sensor: from one side at 12-28 m a body facing away
  # scans much like one facing the sensor, an ambiguity a model this small cannot settle.
  placement: {distance: table, heading_deg: [-90.0, 90.0]}
crop: {rule: ideal}
empty_frames: skip
output: {hdf5: true, release: false, summary: true, summary_scans: 4}
