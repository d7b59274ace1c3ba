# The demo's pretraining domain: OS1-128 (1024 x 10 Hz), the free body, built-in motions,
# LiDARHuman26M's mounting heights and distance mix. 512 train + 128 test frames.
seed: 1
sensor: ouster-os1-128
noise: true
body: free
motions:
  kinds: [walking, jogging, waving, bowing, phoning, squatting, boxing, stretching]
  style:
    walking: {turning: [-30.0, 30.0]}
subjects: {count: 6, betas_std: 1.0}
train: {sequences: 16, frames: 32}
test: {sequences: 4, frames: 32}
scene:
  mount: {heights: [4.9, 5.7, 6.5], tilt_deg: [6.0, 10.0]}
  placement: {distance: table}
crop: {rule: ideal}
empty_frames: skip
output: {hdf5: true, release: false, summary: true, summary_scans: 4}
