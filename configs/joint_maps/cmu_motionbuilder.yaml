# Joint map: CMU cgspeed BVH, MotionBuilder-friendly release (LeftUpLeg/LeftLeg/LowerBack/Spine1/Neck1).
# Every rotation channel ZYX; frame 0 is a T-pose added by the converter, hence skip_frames: 1.
# 'LeftShoulder' is the clavicle here; the lower neck 'Neck' is absorbed (Neck1 is SMPL's neck).
# Schema: see the docstring of motions/bvh.py. SMPL hands (22/23) stay unmapped (no finger capture).
name: cmu_motionbuilder
units: 0.0564444   # metres per BVH unit (1/0.45 inch)
up: y
skip_frames: 1
joints:   # SMPL joint: BVH joint
  pelvis: Hips
  left_hip: LeftUpLeg
  right_hip: RightUpLeg
  spine1: LowerBack
  left_knee: LeftLeg
  right_knee: RightLeg
  spine2: Spine
  left_ankle: LeftFoot
  right_ankle: RightFoot
  spine3: Spine1
  left_foot: LeftToeBase
  right_foot: RightToeBase
  neck: Neck1
  left_collar: LeftShoulder
  right_collar: RightShoulder
  head: Head
  left_shoulder: LeftArm
  right_shoulder: RightArm
  left_elbow: LeftForeArm
  right_elbow: RightForeArm
  left_wrist: LeftHand
  right_wrist: RightHand
# CMU thighs are abducted 20 degrees at rest: align the limbs with the target's T-pose.
align: [left_hip, right_hip, left_knee, right_knee, left_shoulder, right_shoulder, left_elbow, right_elbow]
# Knees and elbows bend about their own measured axis, turned onto SMPL's (no sideways elbow bend).
hinges: [left_knee, right_knee, left_elbow, right_elbow]
