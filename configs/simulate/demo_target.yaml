# The demo's held-out target domain, standing in for real data: another sensor preset
# (OS1-64), stronger range noise, other subjects and another motion mix. Fine-tuning sees
# a small fraction of its training sequences; its test split scores every model.
seed: 2
sensor: ouster-os1-64
noise: {range_sigma_m: 0.05}
body: free
motions:
  kinds: [walking, waving, drinking, clapping, kicking, picking_up, looking_around, crossing_arms]
  style:
    walking: {turning: [-40.0, 40.0]}
subjects: {count: 4, betas_std: 1.5}
train: {sequences: 40, frames: 48}
test: {sequences: 12, frames: 48}
scene:
  mount: {heights: [4.9, 5.7], tilt_deg: [8.0, 12.0]}
  # Initial facing within ±90° of the sensor: from one side at 12-28 m a body facing away
  # scans much like one facing the sensor, an ambiguity a model this small cannot settle.
  placement: {distance: table, heading_deg: [-90.0, 90.0]}
crop: {rule: ideal}
empty_frames: skip
output: {hdf5: true, release: false, summary: true, summary_scans: 4}
