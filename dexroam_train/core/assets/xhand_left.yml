# dex-retargeting config: the 25 WebXR hand joints (wrist-local, XHand hand-link axes) -> XHand left,
# vector retargeting with the public DexRoam alignment's settings. urdf_path is relative to this
# file. Built by dexroam_train.data_adapters.alignment.hands.HandRetargeter.
retargeting:
  type: vector
  urdf_path: xhand_left.urdf
  # null = every revolute joint of the URDF, in pinocchio's order (reordered to SDK order by name)
  target_joint_names: null
  # wrist -> fingertip of thumb, index, middle, ring, pinky
  target_origin_link_names: [left_hand_link, left_hand_link, left_hand_link, left_hand_link, left_hand_link]
  target_task_link_names: [left_hand_thumb_rota_tip, left_hand_index_rota_tip, left_hand_mid_tip, left_hand_ring_tip, left_hand_pinky_tip]
  # WebXR hand joint indices: 0 wrist; 4, 9, 14, 19, 24 tips
  target_link_human_indices: [[0, 0, 0, 0, 0], [4, 9, 14, 19, 24]]
  scaling_factor: 1.2
  normal_delta: 0.008
  huber_delta: 0.02
  add_dummy_free_joint: false
  low_pass_alpha: 0.5
