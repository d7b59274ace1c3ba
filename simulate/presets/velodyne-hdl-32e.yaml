name: velodyne-hdl-32e
kind: spinning
rate_hz: 10.0
min_range_m: 0.4
max_range_m: 100.0
range_resolution_m: 0.002
columns: 2170
column_period_s: 4.608e-05
start_azimuth_deg: 180.0
spin: cw
column_window: null
beams:
  elevation_deg: [-30.67, -9.3299999, -29.33, -8.0, -28.0, -6.6700001, -26.67, -5.3299999, -25.33, -4.0,
    -24.0, -2.6700001, -22.67, -1.33, -21.33, 0.0, -20.0, 1.33, -18.67, 2.6700001, -17.33, 4.0, -16.0,
    5.3299999, -14.67, 6.6700001, -13.33, 8.0, -12.0, 9.3299999, -10.67, 10.67]
  azimuth_offset_deg: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_offset_s: [0.0, 0.0, 1.152e-06, 1.152e-06, 2.304e-06, 2.304e-06, 3.456e-06, 3.456e-06, 4.608e-06,
    4.608e-06, 5.76e-06, 5.76e-06, 6.912e-06, 6.912e-06, 8.064e-06, 8.064e-06, 9.216e-06, 9.216e-06, 1.0368e-05,
    1.0368e-05, 1.152e-05, 1.152e-05, 1.2672e-05, 1.2672e-05, 1.3824e-05, 1.3824e-05, 1.4976e-05, 1.4976e-05,
    1.6128e-05, 1.6128e-05, 1.728e-05, 1.728e-05]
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
  detect_range_m: 50.0
  detect_softness: 0.3
  divergence_rad: 0.0
  subrays: 7
  mix_distance_m: 0.3
  intensity_sigma: 0.0
intensity:
  body_reflectivity: 0.5
  background_reflectivity: 0.2
  attenuation_per_m: 0.004
source: ros-drivers/velodyne velodyne_pointcloud/params/32db.yaml @29abd0e (Modified BSD, see LICENSES/ros-velodyne-BSD.txt);
  firing timing from rawdata.cc/rawdata.h
notes: Nominal HDL-32E. Accuracy, divergence and range limits not confirmed from a datasheet [unverified].
