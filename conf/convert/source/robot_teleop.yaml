# Raw Astribot-XHand teleop logs (one directory per episode; layout in docs/robot_teleop_format.md).
# Multi-rate streams are synchronized onto the head-camera timestamps; the shared action-semantic
# stage builds the actions. `reader` implements dexroam_train.data_adapters.reader.EpisodeReader.
name: robot_teleop
reader:
  _target_: dexroam_train.data_adapters.robot_teleop.RobotTeleopReader
  sbs_width: 1280            # expected side-by-side JPEG size (two views split at the midpoint)
  sbs_height: 480
  view_width: 640            # size of each written view; null keeps the half frame
  view_height: 480
  max_extrapolation_s: 0.05  # camera frames may lie this far outside a stream (values held)
  max_gap_s: 0.25            # longest tolerated gap inside a stream
  trim_to_coverage: false    # true: drop end frames not covered by every stream instead of failing
  check_image_sizes: true    # check every JPEG header at read time
  task: null                 # override meta.json's task
  demonstrator_id: null      # override meta.json's operator
  joint_range_check: true    # refuse XHand/head values outside the range (limits + margin)
  joint_range_margin: 0.35   # rad beyond the joint limits that recorded values may reach
  workers: ${workers}        # >1: read and encode that many episodes in parallel processes
  start_method: forkserver   # how workers start: forkserver (libraries imported once) | spawn | fork
