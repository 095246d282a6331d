# python -m dexroam_train.evaluate offline checkpoint=<pretrained_model dir> dataset=<root>
# Open-loop per-component errors per horizon step on held-out episodes, predicted-vs-recorded plots.
checkpoint: null
dataset: null
episodes: val          # val: the episodes the run held out (the checkpoint's dexroam_split.json) | all: every episode of `sources` | [indices]
sources: [robot]
horizon: null          # null: the policy's chunk size
stride: 8              # predict a chunk every `stride` frames
batch_size: 8
compose: true          # errors of the composed chunk trajectory (true) or of per-step relative actions
action_mode: null      # null: the checkpoint's (config.json action_mode); a value is checked against it
seed: 0
device: cpu
max_plots: 2
out_dir: outputs/eval/offline
