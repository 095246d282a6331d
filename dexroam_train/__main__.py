"""`python -m dexroam_train`: the main command.

- With no arguments: the bundled demo (synthetic human + robot demonstrations -> conversion ->
  Human Pretrain + Cotrain FT with a tiny policy -> validation -> export), see dexroam_train/demo.py.
- With arguments: the Hydra training app (conf/train.yaml), e.g.
      python -m dexroam_train policy=groot recipe=pretrain_cotrain_ft \
          data.human.roots=[/d/human] data.robot.roots=[/d/robot] data.robot.num_episodes=25
      python -m dexroam_train -m recipe=robot_only,cotrain data.robot.num_episodes=0,10,25,50
  `--help` lists every entry point; `accelerate launch -m dexroam_train ...` runs DDP.
"""

from __future__ import annotations

import logging
import sys

import hydra
from omegaconf import DictConfig

# The modules behind the entry points the help lists (conf/train.yaml hydra.help); bench/cli_help.py
# and tests/dexroam_train/test_cli_help.py time and check each one's --help.
ENTRY_MODULES = (
    "dexroam_train",
    "dexroam_train.convert",
    "dexroam_train.report",
    "dexroam_train.export",
    "dexroam_train.serve",
    "dexroam_train.evaluate",
    "dexroam_train.core.stats",
)

logger = logging.getLogger("dexroam_train")
_task_started = False  # False while Hydra composes: its exit code 1 then means a config error


@hydra.main(config_path="pkg://dexroam_train.conf", config_name="train", version_base="1.3")
def train(cfg: DictConfig) -> dict:
    global _task_started
    _task_started = True
    from accelerate import PartialState

    from dexroam_train.training.recipes import run

    try:
        result = run(cfg)
    except (
        ValueError,
        KeyError,
        FileNotFoundError,
    ) as e:  # bad input: a clear message, no traceback
        print(f"[dexroam_train] error: {e}", file=sys.stderr)
        sys.exit(2)
    if not PartialState().is_main_process:  # one summary line per DDP job, not per rank
        return result
    if result["status"] == "not_applicable":
        print(
            f"[dexroam_train] not applicable: {result['reason']} (written {cfg.output_dir}/results.json)"
        )
    else:
        val = result.get("val", {})
        summary = ", ".join(f"{k}={v:.3g}" for k, v in list(val.items())[:4])
        print(
            f"[dexroam_train] {result['recipe']} done in {result['seconds']:.1f}s; "
            f"checkpoint {result.get('checkpoint')}; val {summary} ...; results {cfg.output_dir}/results.json"
        )
    return result


def main() -> None:
    from dexroam_train.training.console import quiet_known_warnings

    quiet_known_warnings()  # before LeRobot / torchvision are imported
    if len(sys.argv) == 1:
        from dexroam_train.demo import main as demo_main

        demo_main()
        return
    try:
        train()
    except SystemExit as exc:
        # Hydra reports a bad override (unknown key, wrong type: the typed config) and exits 1
        # before the task starts: a settings error, exit code 2 as for every other one
        if exc.code == 1 and not _task_started:
            sys.exit(2)
        raise


if __name__ == "__main__":
    main()
