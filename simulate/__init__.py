"""The LiDAR simulator. Heavy parts (the ray caster) are imported lazily, so that
`simulate.layout`, the dataset contract, can be used on a machine without Embree."""
