# Embodiment alignment for the Astribot S1-like robot: the public DexRoam alignment's constants.
# Loaded by dexroam_train.data_adapters.alignment.embodiment.EmbodimentConfig.load("s1"); the
# human_capture reader takes `embodiment: s1` (this file), a path to an operator's own copy, or a
# mapping of keys to override (docs/human_capture_format.md, "Embodiment alignment").
#
# Recorder poses are z-up (x forward, y left, z up); a stored joint's local z is the native
# WebXR +Y of that joint.

# Root frame: front = horizontal projection of this local axis of the first joint that gives one
# (the next joints are fallbacks), else the previous frame's front, else default_front.
forward_joints: [hips, chest]
forward_axis: [0, 0, 1]
default_front: [1, 0, 0]
origin_joint: hips          # root origin = this joint's position with z := ground_z (the floor)
ground_z: 0.0
# A: a vector (left, up, front) in the human root frame is (front, left, up) in the robot base.
base_from_root: [[0, 0, 1], [1, 0, 0], [0, 1, 0]]

# Per component: rotation = A R_H^T R_joint C K, position = position_scale * A R_H^T
# (p_joint - o_H) + offset (metres, base axes). C = `rotation`, K = `correction` (rows).
components:
  torso:
    joint: chest
    rotation: [[0, 1, 0], [0, 0, 1], [1, 0, 0]]
    correction: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    position_scale: 1.0
    offset: [0, 0, 0]
  arm_left:
    joint: left-hand-wrist-twist      # the body-tracking wrist, not the hand-tracking one
    rotation: [[0, 0, -1], [0, -1, 0], [-1, 0, 0]]
    correction: [[0, 0, -1], [0, 1, 0], [1, 0, 0]]
    position_scale: 1.0
    offset: [0, 0, 0]
  arm_right:
    joint: right-hand-wrist-twist
    rotation: [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    correction: [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    position_scale: 1.0
    offset: [0, 0, 0]

# Head [yaw, pitch] (yaw > 0 = look left, pitch > 0 = nose down). The public alignment does not
# clip; head_clip: true clips to head_limits (null = the S1 head: yaw +-1.57, pitch +-1.22 rad).
head_clip: false
head_limits: null
