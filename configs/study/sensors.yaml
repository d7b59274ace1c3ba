# Sensor-pattern generalization: train on each sensor, test on every sensor.
#   lidarcap study sensors --config configs/study/sensors.yaml
name: sensors
out: runs/study-sensors
simulate: configs/simulate/demo_source.yaml     # everything but the sensor
sensors: [ouster-os1-128, ouster-os1-64, velodyne-hdl-64e, velodyne-vlp-32c]
train: configs/train/tiny.yaml
train_overrides: {epochs: 25}
