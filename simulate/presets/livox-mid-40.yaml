name: livox-mid-40
kind: pattern
rate_hz: 10.0
min_range_m: 1.0
max_range_m: 260.0
range_resolution_m: 0.001
columns: 0
column_period_s: null
start_azimuth_deg: 180.0
spin: cw
column_window: null
beams: null
pattern:
  file: livox/mid40.npy
  rays_per_frame: 24000
lidar_to_sensor: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
noise:
  range_sigma_m: 0.02
  laser_bias_sigma_m: 0.0
  bias_seed: 0
  quantize: true
  drop_rate: 0.0
  detect_reflectivity: 0.1
  detect_range_m: 130.0
  detect_softness: 0.3
  divergence_rad: 0.00089
  subrays: 7
  mix_distance_m: 0.3
  intensity_sigma: 0.0
intensity:
  body_reflectivity: 0.5
  background_reflectivity: 0.2
  attenuation_per_m: 0.004
source: Livox-SDK/livox_laser_simulation scan_mode pattern via mujoco-lidar 0.3.5 scan_mode (MIT, see
  LICENSES/mujoco-lidar-MIT.txt)
notes: 24000 rays per 10 Hz frame consumed cyclically (reference/sensors.md 4), fired at a uniform rate
  (the CSV time column is not in the shipped arrays). Accuracy 2 cm 1-sigma at 20 m, divergence 0.89 mrad,
  minimum range 1 m (HELIOS++ / datasheet, reference/sensors.md 5); 260 m maximum from the datasheet [unverified].
