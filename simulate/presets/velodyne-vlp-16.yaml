name: velodyne-vlp-16
kind: spinning
rate_hz: 10.0
min_range_m: 0.09144
max_range_m: 100.0
range_resolution_m: 0.002
columns: 1808
column_period_s: 5.5296e-05
start_azimuth_deg: 180.0
spin: cw
column_window: null
beams:
  elevation_deg: [-15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0,
    15.0]
  azimuth_offset_deg: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_offset_s: [0.0, 2.304e-06, 4.608e-06, 6.912e-06, 9.216e-06, 1.152e-05, 1.3824e-05, 1.6128e-05,
    1.8432e-05, 2.0736e-05, 2.304e-05, 2.5344e-05, 2.7648e-05, 2.9952e-05, 3.2256e-05, 3.456e-05]
  origin_m: null
  range_offset_m: null
pattern: null
lidar_to_sensor: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
noise:
  range_sigma_m: 0.03
  laser_bias_sigma_m: 0.01
  bias_seed: 0
  quantize: true
  drop_rate: 0.0
  detect_reflectivity: 0.1
  detect_range_m: 50.0
  detect_softness: 0.3
  divergence_rad: 0.0007
  subrays: 7
  mix_distance_m: 0.3
  intensity_sigma: 0.0
intensity:
  body_reflectivity: 0.5
  background_reflectivity: 0.2
  attenuation_per_m: 0.004
source: ros-drivers/velodyne velodyne_pointcloud/params/VLP16db.yaml @29abd0e (Modified BSD, see LICENSES/ros-velodyne-BSD.txt);
  firing timing from rawdata.cc/rawdata.h
notes: 'Nominal VLP-16: accuracy 3 cm, divergence 0.7 mrad, 0.09144-100 m (HELIOS++, reference/sensors.md
  5).'
