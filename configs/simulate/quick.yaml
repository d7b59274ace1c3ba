# A small synthetic LiDARHuman26M-style dataset to try the simulator end to end:
# 160 frames (train 4 x 32, test 1 x 32) in well under a minute on 2 cores.
#   lidarcap simulate --config configs/simulate/quick.yaml --out out/quick
seed: 0
sensor: ouster-os1-128            # configs/sensors/ouster-os1-128.yaml, 1024 x 10 Hz
body: free
noise: true                       # the sensor's noise model
motions:
  kinds: [walking, jogging, waving, bowing, phoning]
  style:
    walking: {turning: [-30.0, 30.0]}
subjects: {count: 4, betas_std: 1.0}
train: {sequences: 4, frames: 32}
test: {sequences: 1, frames: 32}
scene:
  mount: {heights: [4.9, 5.7, 6.5]}   # LiDARHuman26M's three scenes
  placement: {distance: table}        # the paper's distance distribution, 11-29 m
crop: {rule: ideal}
empty_frames: skip
output: {hdf5: true, release: true, summary: true, summary_scans: 4}
