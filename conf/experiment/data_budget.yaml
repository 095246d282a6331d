# @package _global_
# The paper's data-budget study: 50 human demonstrations fixed per task, robot budgets swept with
#   python -m dexroam_train -m +experiment=data_budget recipe=robot_only,cotrain,pretrain_ft,pretrain_cotrain_ft \
#       data.robot.num_episodes=0,10,25,50 data.human.roots=[...] data.robot.roots=[...]
# With several tasks in the datasets, every count is per task (budget_per_task), as in the paper;
# data.robot.num_val_episodes robot demos per task are held out for validation on top of the budget.
data:
  budget_per_task: true
  human:
    num_episodes: 50
