# Joint map: CMU cgspeed BVH, 3dsMax-friendly release (LeftHip/LeftKnee/lowerback/Chest2/LeftCollar).
# ZYX channels except ZXY on the arm joints (the parser reads each joint's order); no T-pose frame.
# 'LeftShoulder' is the humerus here; 'lowerneck' is absorbed (Neck is SMPL's neck).
# Schema: see the docstring of motions/bvh.py. SMPL hands (22/23) stay unmapped (no finger capture).
name: cmu_3dsmax
units: 0.0564444   # metres per BVH unit (1/0.45 inch)
up: y
skip_frames: 0
joints:   # SMPL joint: BVH joint
  pelvis: Hips
  left_hip: LeftHip
  right_hip: RightHip
  spine1: lowerback
  left_knee: LeftKnee
  right_knee: RightKnee
  spine2: Chest
  left_ankle: LeftAnkle
  right_ankle: RightAnkle
  spine3: Chest2
  left_foot: LeftToe
  right_foot: RightToe
  neck: Neck
  left_collar: LeftCollar
  right_collar: RightCollar
  head: Head
  left_shoulder: LeftShoulder
  right_shoulder: RightShoulder
  left_elbow: LeftElbow
  right_elbow: RightElbow
  left_wrist: LeftWrist
  right_wrist: RightWrist
# CMU thighs are abducted 20 degrees at rest: align the limbs with the target's T-pose.
align: [left_hip, right_hip, left_knee, right_knee, left_shoulder, right_shoulder, left_elbow, right_elbow]
# Knees and elbows bend about their own measured axis, turned onto SMPL's (no sideways elbow bend).
hinges: [left_knee, right_knee, left_elbow, right_elbow]
