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
    "dexroam_train.synthetic",
    "dexroam_train.core.stats",
)

logger = logging.getLogger("dexroam_train")
_task_started = False  # False while Hydra composes: its exit code 1 then means a config error


@hydra.main(config_path="pkg://dexroam_train.conf", config_name="train", version_base="1.3")
def train(cfg: DictConfig) -> dict:
    global _task_started
    _task_started = True
    if cfg.get("study") is not None:
        return _study(cfg)
    from accelerate import PartialState
    from hydra.core.hydra_config import HydraConfig

    from dexroam_train.training.interrupt import INTERRUPTED_EXIT, STOP, TrainingInterrupted
    from dexroam_train.training.recipes import run
    from dexroam_train.training.resume import resume_command

    STOP.install()  # Ctrl-C / SIGTERM: stop at a step boundary (training/interrupt.py)
    try:
        result = run(cfg, overrides=list(HydraConfig.get().overrides.task))
    except TrainingInterrupted as stop:
        if PartialState().is_main_process:
            print(
                f"[dexroam_train] interrupted ({STOP.signal_name}): {stop}\n"
                f"[dexroam_train] continue with: {resume_command(stop.output_dir)}",
                file=sys.stderr,
                flush=True,
            )
        sys.exit(INTERRUPTED_EXIT)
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


# what a study command line may set besides study.*: everything else is the study's own choice
_STUDY_KEYS = ("study.", "+study.", "output_dir=", "+experiment=", "experiment=", "hydra.")


def _study(cfg: DictConfig) -> dict:
    """+experiment=sim_study: the study in miniature (dexroam_train/study/, docs/sim_study.md)."""
    from hydra.core.hydra_config import HydraConfig

    from dexroam_train.study.runner import StepFailed, run_study, settings_from_node

    others = [o for o in HydraConfig.get().overrides.task if not o.startswith(_STUDY_KEYS)]
    try:
        if others:
            raise ValueError(
                f"{others[0]}: the study sets the training runs itself; set study.<key> "
                "(conf/experiment/sim_study.yaml lists them) or output_dir=..."
            )
        written = run_study(settings_from_node(cfg.study), cfg.output_dir)
    except ValueError as e:  # a bad setting: one line, exit 2
        print(f"[dexroam_train] error: {e}", file=sys.stderr)
        sys.exit(2)
    except StepFailed as e:
        print(f"[dexroam_train] study stopped: {e}", file=sys.stderr)
        print(
            f"[dexroam_train] the same command with output_dir={cfg.output_dir} continues it",
            file=sys.stderr,
        )
        sys.exit(1)
    print(f"[dexroam_train] study written to {cfg.output_dir}:")
    for what, path in written.items():
        print(f"  {what}: {path}")
    return {"status": "done", "report": {k: str(v) for k, v in written.items()}}


def _run_dir_is_output_dir(flags: list[str], overrides: list[str]) -> list[str]:
    """With output_dir=<dir>, Hydra's own files (.hydra/, the log) go there too: everything of
    a run in one place. A sweep (-m) keeps Hydra's per-job directories."""
    given = [o.split("=", 1)[1] for o in overrides if o.startswith("output_dir=")]
    multirun = "-m" in flags or "--multirun" in flags
    if given and not multirun and not any(o.startswith("hydra.run.dir=") for o in overrides):
        return [*overrides, f"hydra.run.dir={given[-1]}"]
    return overrides


def main() -> None:
    from dexroam_train.cli import hydra_argv, refuse_unknown_keys, split_argv
    from dexroam_train.console import quiet_known_warnings

    quiet_known_warnings()  # before LeRobot / torchvision are imported
    if len(sys.argv) == 1:
        from dexroam_train.demo import main as demo_main

        demo_main()
        return
    flags, overrides = split_argv(hydra_argv(sys.argv[1:]))
    refuse_unknown_keys("train", overrides, "dexroam_train")
    sys.argv = [sys.argv[0], *flags, *_run_dir_is_output_dir(flags, overrides)]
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
