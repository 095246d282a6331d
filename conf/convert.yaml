# python -m dexroam_train.convert source=<name> input=<dir or files> output=<dir> task="..."
# Sources are the Hydra group conf/convert/source/<name>.yaml; each names the reader it builds.
defaults:
  - source: dexroam_hdf5
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: default
  - _self_

input: ???                # a directory (searched recursively) or a file, or a list [a.hdf5, b.hdf5]
output: ???               # the dataset root to create (refused if it exists, unless overwrite=true)
task: ""                  # language task for episodes whose source gives none
repo_id: local/dexroam    # LeRobotDataset(repo_id, root=output)
fps: 30                   # nominal frame rate of the written dataset
action_mode: relative     # relative | absolute (the paper's ablation)
stage: aligned            # human captures: aligned | retargeted_absolute (the stage list)
workers: 1                # episodes read (human captures: and aligned) and encoded in parallel processes
resize: null              # [H, W] to resize both views (true = [480, 640]); null keeps the source size
on_error: raise           # raise | skip (skip converts the good files and lists the bad ones)
overwrite: false
progress: true
robot_type: astribot_s1_xhand
encode_workers: 2         # parallel encoder threads (one per stereo view)
video:
  vcodec: h264            # h264 | hevc | libsvtav1 (LeRobot's default, slower to encode)
  crf: 23
  preset: ultrafast
  gop: 2                  # keyframe interval; short keeps random access cheap, as in LeRobot
  pix_fmt: yuv420p
  threads: null           # per encoder; null = half the cores each (views encode in parallel)

hydra:
  # a converter must not litter the working directory: no outputs/, no .hydra/, no log file
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
  searchpath:
    - pkg://dexroam_train.conf.convert
  help:
    app_name: dexroam_train.convert
    header: |
      dexroam_train.convert: DexRoam HDF5 / human capture / robot teleop episodes -> LeRobot v3.0.

      Usage:
        python -m dexroam_train.convert source=dexroam_hdf5 input=<dir or files> output=<dir> task="..."
      Common overrides: fps=30 repo_id=local/dexroam resize=[480,640] action_mode=relative|absolute
        on_error=raise|skip overwrite=true encode_workers=2 video.vcodec=h264|libsvtav1
        source.reader.source_tag=auto|robot|human   (dexroam_hdf5: public alignment outputs are human)
        stage=aligned|retargeted_absolute workers=2 source.reader.temporal.robot_dir=<robot HDF5 folder>
        source.reader.task_map=<tasks.yaml>   (human_capture)
      Show the composed config: python -m dexroam_train.convert --cfg job input=... output=...
    footer: |
      Sources (group `source`, conf/convert/source/*.yaml) build an EpisodeReader via `reader._target_`.
    template: |
      ${hydra.help.header}
      == Config ==
      $CONFIG
      ${hydra.help.footer}
