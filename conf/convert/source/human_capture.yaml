# DexRoam recorder captures (Quest 3 body/hand/head poses + ZED Mini side-by-side stereo; one
# episodeNNNN.h5 per episode; format in docs/human_capture_format.md) -> the alignment stages
# (embodiment, hands, temporal, action semantic) -> LeRobot v3.0, episodes tagged source=human.
#   python -m dexroam_train.convert source=human_capture input=<run dir or files> output=<dir> \
#       task="..." source.reader.temporal.robot_dir=<robot DexRoam HDF5 folder>
# Stage lists: stage=aligned (all stages) | retargeted_absolute (no resampling, absolute actions);
#   source.reader.temporal.enabled=false drops resampling only (the paper's ablation).
name: human_capture
reader:
  _target_: dexroam_train.data_adapters.human_capture.HumanCaptureReader
  _convert_: all             # plain dicts/lists for the reader
  task: null                 # task text for every file (overrides the mapping file and task=)
  default_task: ${task}      # the converter's task=... for files the mapping file does not name
  task_map: null             # YAML/JSON file: file or folder -> task, demonstrator (docs)
  demonstrator_id: null      # demonstrator for every file (else the mapping file's)
  stage: ${stage}            # aligned | retargeted_absolute
  stages: null               # or an explicit list, e.g. [embodiment, hands, action_semantic]
  action_mode: ${action_mode}
  embodiment: s1             # conf/embodiment/<name>.yaml or a path: the public constants
  hands: xhand               # conf/hands/<name>.yaml: dex-retargeting XHand settings
  temporal:
    enabled: true            # false = the paper's no-resampling ablation
    target_length: null      # N_r given directly, or...
    robot_dataset: null      # ...mean robot episode length of the same task in this LeRobot root
    robot_task: null         # task text to look up there (default: the episode's task)
    robot_dir: null          # ...or mean length of the robot DexRoam HDF5 files in this folder
    speed_factor: null       # ...or N_r = N_h / speed_factor
    length_ratio: null       # ...or N_r = ratio * N_h
    fps: null                # timestamps of the result; null = robot dataset fps, else 30
  max_gap_frames: 5          # runs of non-finite matrices up to this long are interpolated
  max_missing_frames: 3      # stereo frames that may be missing (failed grabs), paired by time
  crop_size: [1280, 720]     # per-view center crop at the 1920x1080 view (scaled otherwise)
  image_size: [640, 480]     # per-view output [W, H]
  resize_interpolation: linear  # linear (about 2x faster) | area, when shrinking the crop
  workers: ${workers}        # >1: read, align and encode that many episodes in parallel
  start_method: forkserver   # how workers start: forkserver (libraries imported once) | spawn | fork
