name: waymo-top
kind: spinning
rate_hz: 10.0
min_range_m: 0.5
max_range_m: 75.0
range_resolution_m: 0.0
columns: 2650
column_period_s: null
start_azimuth_deg: 180.0
spin: cw
column_window: null
beams:
  elevation_deg: [2.5028, 2.3214, 2.1602, 1.9888, 1.8209, 1.6502, 1.4939, 1.3222, 1.1633, 0.9914, 0.8101,
    0.6482, 0.4834, 0.3202, 0.1646, -0.0116, -0.1893, -0.342, -0.5054, -0.6828, -0.845, -1.0198, -1.1886,
    -1.3669, -1.5409, -1.7571, -1.9649, -2.1894, -2.4374, -2.6684, -2.9255, -3.2088, -3.4652, -3.7707,
    -4.068, -4.3656, -4.6814, -5.0239, -5.3608, -5.7155, -6.0911, -6.4573, -6.8451, -7.248, -7.6455, -8.0818,
    -8.5225, -8.9572, -9.4215, -9.8853, -10.3691, -10.8297, -11.3322, -11.8229, -12.3644, -12.9086, -13.4378,
    -13.9838, -14.5375, -15.0764, -15.6893, -16.3003, -16.9119, -17.5468]
  azimuth_offset_deg: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_offset_s: null
  origin_m: null
  range_offset_m: null
pattern: null
lidar_to_sensor: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
noise:
  range_sigma_m: 0.02
  laser_bias_sigma_m: 0.01
  bias_seed: 0
  quantize: true
  drop_rate: 0.0
  detect_reflectivity: 0.1
  detect_range_m: 37.5
  detect_softness: 0.3
  divergence_rad: 0.0
  subrays: 7
  mix_distance_m: 0.3
  intensity_sigma: 0.0
intensity:
  body_reflectivity: 0.5
  background_reflectivity: 0.2
  attenuation_per_m: 0.004
source: 'reference/sensors.md 3: TOP beam inclinations of segment 1024360143612057520_3580_000_3600_000
  (waymo-research/waymo-open-dataset utils/testdata/pvps_data_one_frame.tfrecord); 64 x 2650 range image'
notes: Beams listed top to bottom (range-image row order). Inclinations are per-vehicle calibration. 75
  m truncation (WOD paper); minimum range, noise and timing (uniform columns, all beams together) are
  assumptions [unverified]. Check the Waymo Open Dataset licence before commercial use of these calibration
  values.
