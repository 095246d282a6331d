# Embodiment alignment for the S1-like robot (DESIGN sections 4 and 8).
# Loaded by dexroam_train.data_adapters.alignment.embodiment.EmbodimentConfig.load("s1");
# the human_capture reader takes `embodiment: s1` (this file) or a path to your own copy.

# WebXR world (y up, -z forward, local-floor origin on the ground) -> z-up world:
# x_world = -z_webxr (forward), y_world = -x_webxr (left), z_world = y_webxr (up).
world_from_webxr: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]]
# Gravity in the z-up world; the root frame's z axis is -gravity/|gravity| (paper, section 3.2).
gravity: [0, 0, -1]
# Forward axis of the pelvis (WebXR `hips` joint) in its own frame: WebXR joints look along -Z.
pelvis_forward_axis: [0, 0, -1]
# Head command limits [[yaw_lo, yaw_hi], [pitch_lo, pitch_hi]] rad; null = layout.HEAD_LIMITS
# (S1 head: yaw +-1.57, pitch +-1.22). Signs: yaw about +z then pitch about +y (right-hand rule):
# yaw > 0 = look left, pitch > 0 = look down, as the S1-like model's head joints (docs/human_capture_format.md).
head_limits: null

# Per component, with H_T_joint = [R_J | p]: T_link = [R_J R | position_scale * p + root_offset + R_J translation]
# (the joint position is scaled and offset in F_H; the link offset `translation` is not scaled)
# rotation columns = the robot link's x, y, z axes written in the human joint frame.
# WebXR joint frames (headset, hips/chest, hand wrist): -Z forward / along the fingers, +Y up /
# out of the back of the hand, +X right. Robot link frames (torso, head, EE): x forward / along
# the fingers, y left, z up / out of the back of a palm-down hand. Hence the same axis map for
# all four components; positions stay in F_H metres (scale 1, no offset: identity-ish).
components:
  torso:      # <- WebXR `chest`
    rotation: [[0, -1, 0], [0, 0, 1], [-1, 0, 0]]
    translation: [0, 0, 0]
    root_offset: [0, 0, 0]
    position_scale: 1.0
  arm_left:   # <- left hand `wrist` joint
    rotation: [[0, -1, 0], [0, 0, 1], [-1, 0, 0]]
    translation: [0, 0, 0]
    root_offset: [0, 0, 0]
    position_scale: 1.0
  arm_right:  # <- right hand `wrist` joint
    rotation: [[0, -1, 0], [0, 0, 1], [-1, 0, 0]]
    translation: [0, 0, 0]
    root_offset: [0, 0, 0]
    position_scale: 1.0
  head:       # <- headset pose (viewer); only yaw and pitch are kept
    rotation: [[0, -1, 0], [0, 0, 1], [-1, 0, 0]]
    translation: [0, 0, 0]
    root_offset: [0, 0, 0]
    position_scale: 1.0
