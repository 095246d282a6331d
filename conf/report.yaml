# python -m dexroam_train.report sweep_dir=<a Hydra multirun directory of python -m dexroam_train -m ...>
# The data-budget study: report.csv, report.md and report.png (docs/training.md).
sweep_dir: ???     # the sweep directory (every results.json under it is one run)
out_dir: null      # where to write (null: the sweep directory)
