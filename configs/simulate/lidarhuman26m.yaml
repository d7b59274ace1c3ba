# A synthetic dataset shaped like LiDARHuman26M (Li et al., CVPR 2022; reference/lidarcap.md).
#   lidarcap simulate --config configs/simulate/lidarhuman26m.yaml --out out/lh26m --workers 2
#
# Taken from the sources (verified):
# - 10 Hz frames, LiDAR frame z up, human-only crops fixed to 512 points (lidarcap.md §1.2, §2.1);
# - sensor 4.9 / 5.7 / 6.5 m above the ground, the three capture scenes (§1.3);
# - the paper's distance distribution of frames, 11-29 m (§9 table);
# - 184,048 frames in total, the test split 24,032 frames incl. padding (§1.4, §9):
#   here 500 train sequences x 320 frames = 160,000 and 75 test sequences x 320 = 24,000
#   (320 = 20 windows of 16, so no padding), 184,000 frames in all;
# - 20 kinds of daily motions (§9; the paper names walking, swimming, running, phoning,
#   bowing; the other 15 are motions.library's choice), 13 performers.
# Not verified, set here by choice:
# - the sensor. The paper is commonly described as using a 128-beam Ouster OS1 (§8), but
#   its points per person are a measured fact and the sensor is not (lidarcap.md asks to
#   calibrate the sensor against the totals). The paper's mean is 143.5 points per frame
#   (26,414,383 points / 184,048 frames). No OS1-128 mode comes near it under the paper's
#   distance mix: 1024 columns give about 30, 2048 columns pitched down 6-10° about 60.
#   The denser OS2-128 (0.18° beam spacing) at 2048 columns, pitched down 10-20° so that
#   its narrow 22.5° field of view covers people at 11-29 m from 4.9-6.5 m up, gives
#   about 117, the closest of the presets; it is the default here. For the OS1-128
#   reading: --set sensor=ouster-os1-128 --set scene.mount.tilt_deg=[6,10].
# - sequence length (the real ones run 15-30 minutes), the motion mix, walking turn rates,
#   subject shapes (β ~ N(0, 1); the real labels carry β = 0 where not fitted).
seed: 2022
sensor: ouster-os2-128
sensor_overrides: {columns: 2048}
noise: true
body: free
motions:
  kinds: [walking, running, jogging, swimming, phoning, bowing, waving, jumping, squatting, stretching,
          kicking, boxing, clapping, turning_around, looking_around, sit_stand, picking_up, dancing,
          crossing_arms, drinking]
  # Locomotion turns, so that 32 s paths stay within 11-29 m of the sensor.
  style:
    walking: {turning: [10.0, 40.0], speed: [0.8, 1.2]}
    jogging: {turning: [25.0, 60.0]}
    running: {turning: [40.0, 80.0]}
  fps: 20.0
subjects: {count: 13, betas_std: 1.0}
train: {sequences: 500, frames: 320}
test: {sequences: 75, frames: 320}
scene:
  mount: {heights: [4.9, 5.7, 6.5], height_mode: choice, tilt_deg: [10.0, 20.0]}
  placement: {distance: table, range: [11.0, 29.0], azimuth_deg: [-45.0, 45.0]}
  ground: {enabled: true}
crop: {rule: ideal}
empty_frames: skip
label_time: hit
output: {hdf5: true, release: true, ply_format: binary, raw: true, imu: false, summary: true, summary_scans: 6}
