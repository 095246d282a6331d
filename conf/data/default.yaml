# Datasets: lists of local LeRobot v3.0 roots per source. A root holding both sources (one dataset
# split by its episodes' source) goes once in `mixed_roots`; a root in two lists is refused.
# Every dataset is checked before training (widths, cameras, image sizes, fps, action mode,
# tasks, episodes for the validation hold-out and the budgets): all problems in one error.
# The action chunk is the policy's (policy.chunk_size), normalization too (policy.per_source_stats).
video_backend: pyav
drop_last_frames: 0             # episode-aware sampling: skip windows starting in the last N frames
item_cache_mb: 0                # keep items in memory once read, up to this many MiB (0: off); on
                                # small data each frame is drawn many times and decoding dominates
budget_per_task: false          # true: num_episodes / num_val_episodes count per task (multi-task data)
mixed_roots: []
robot:
  roots: []
  num_episodes: null            # training budget (null: all non-validation episodes)
  num_val_episodes: 2           # held-out validation episodes (fixed by val_seed, not by budget)
  val_seed: 0
human:
  roots: []
  num_episodes: null
