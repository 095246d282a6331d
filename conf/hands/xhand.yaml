# Hand retargeting: 25 WebXR hand joints (wrist-local, XHand hand-link axes) -> 12 XHand joints,
# dex-retargeting vector retargeting with the public DexRoam alignment's settings.
# Built with dexroam_train.data_adapters.alignment.hands.build_hand_retargeters(cfg) -> {left, right}.
retargeting_type: vector  # 5 wrist -> fingertip vectors (the only type)
scaling_factor: 1.2     # robot/human size ratio applied to the 5 wrist -> fingertip vectors
huber_delta: 0.02       # Huber beta of the per-vector distance (m)
normal_delta: 0.008     # pull toward the previous frame's solution
low_pass_alpha: 0.5     # first-order low-pass on the output (y += alpha (x - y)); outside [0, 1] = off
objective: numpy        # numpy (the library's loss/gradient in numpy, ~4x faster) | torch (dex-retargeting's own)
on_invalid: hold        # hold the previous output | raise, on frames with NaN/inf or degenerate key points
clip_to_limits: false   # the optimizer's bounds are 1e-3 rad wider than the limits; the public output is not clipped
min_hand_span: 0.03     # m; key points all closer to the wrist than this are degenerate
max_hand_span: 0.5      # m; any farther than this is implausible
