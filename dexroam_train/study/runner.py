"""Run the study in miniature: generate -> convert -> distribution -> baseline -> train + evaluate
-> report.

Every step is one of the project's commands (`study.plan`), run as a subprocess with its output in
`logs/<phase>/<name>.log`; a failed one stops the study with its log's tail. Independent steps
run `workers` at a time, one torch thread each (OMP_NUM_THREADS=1). A step whose result is
already on disk is not run again, so the same command continues a killed study. Each finished
step's seconds are kept beside its log (`<name>.seconds`) and each phase's wall clock in
`logs/wall_clock.json`, so a continued study's report times the whole study, not only its last
invocation; the report is rewritten after every evaluation, so a study stopped early still says
what it measured and lists what it did not.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from dexroam_train.study import plan
from dexroam_train.study.config import StudyConfig
from dexroam_train.study.report import write_report  # at import: one code version per study

CHILD_ENV = {
    "MUJOCO_GL": "egl",
    "OMP_NUM_THREADS": "1",
    "HF_HUB_OFFLINE": "1",
    "WANDB_MODE": "disabled",
    "TOKENIZERS_PARALLELISM": "false",
}


class StepFailed(RuntimeError):
    """A step of the study exited non-zero; the message has its command and log tail."""


@dataclass
class Step:
    phase: str
    name: str
    command: list[str]
    seconds: float = 0.0
    skipped: bool = False


@dataclass
class Timeline:
    steps: list[Step] = field(default_factory=list)
    wall: dict[str, float] = field(default_factory=dict)  # phase -> wall-clock seconds

    def by_phase(self) -> dict[str, dict[str, float]]:
        out: dict[str, dict[str, float]] = {}
        for st in self.steps:
            row = out.setdefault(st.phase, {"steps": 0, "run": 0, "cpu_seconds": 0.0})
            row["steps"] += 1
            row["run"] += 0 if st.skipped else 1
            row["cpu_seconds"] += st.seconds
        for phase, row in out.items():
            row["wall_seconds"] = self.wall.get(phase, row["cpu_seconds"])
        return out


class StudyRunner:
    def __init__(self, settings: StudyConfig, root: Path, say=print):
        self.s = settings
        self.p = plan.Paths(root)
        self._lock = threading.Lock()  # one line at a time from the worker threads
        self._report_lock = threading.Lock()  # one report writer at a time
        self.say = lambda line: self._locked(say, line)
        self.timeline = Timeline()

    def _locked(self, say, line: str) -> None:
        with self._lock:
            say(line)

    # ------------------------------------------------------------------ one step
    def step(self, phase: str, name: str, command: list[str], done: Path | None) -> Step:
        """Run `command` unless `done` exists; output to logs/<phase>/<name>.log."""
        st = Step(phase, name, command)
        log = self.p.logs / phase / f"{name}.log"
        recorded = log.with_suffix(".seconds")
        if done is not None and done.exists():
            st.skipped = True
            st.seconds = float(recorded.read_text()) if recorded.exists() else 0.0
            self.timeline.steps.append(st)
            return st
        log.parent.mkdir(parents=True, exist_ok=True)
        self.say(f"[{phase}] {plan.shown(command)}")
        start = time.perf_counter()
        with log.open("w") as f:
            f.write(plan.shown(command) + "\n")
            f.flush()
            # in the study's folder: whatever the user's current folder holds (a stray `h2.py`
            # shadows the HTTP/2 package `python -m` would import from there) stays out of it
            status = subprocess.call(
                command,
                stdout=f,
                stderr=subprocess.STDOUT,
                env={**os.environ, **CHILD_ENV},
                cwd=self.p.root,
            )
        st.seconds = time.perf_counter() - start
        if status == 0:
            recorded.write_text(f"{st.seconds:.3f}\n")
        self.timeline.steps.append(st)
        if status != 0:
            tail = "\n".join(log.read_text().splitlines()[-25:])
            raise StepFailed(f"{phase} {name} failed (exit {status}); {log}:\n{tail}")
        return st

    def parallel(self, phase: str, items: list[tuple[str, list[str], Path | None]]) -> None:
        start = time.perf_counter()
        with ThreadPoolExecutor(max_workers=self.s.workers) as pool:
            futures = [pool.submit(self.step, phase, *item) for item in items]
            for f in futures:
                f.result()
        self._add_wall(phase, time.perf_counter() - start)

    # ------------------------------------------------------------------ wall clock
    def _wall_file(self) -> Path:
        return self.p.logs / "wall_clock.json"

    def _load_wall(self) -> None:
        """The wall clock of this study's earlier invocations (a continued study)."""
        f = self._wall_file()
        self.timeline.wall = json.loads(f.read_text()) if f.exists() else {}

    def _add_wall(self, phase: str, seconds: float) -> None:
        self._set_wall(phase, self.timeline.wall.get(phase, 0.0) + seconds)

    def _set_wall(self, phase: str, seconds: float) -> None:
        with self._lock:
            self.timeline.wall[phase] = seconds
            self.p.logs.mkdir(parents=True, exist_ok=True)
            self._wall_file().write_text(json.dumps(self.timeline.wall, indent=1))

    # ------------------------------------------------------------------ phases
    def generate(self) -> None:
        # a folder without its summary is a killed generation: start it again
        for folder, summary in (
            (self.p.demos_robot, "teleop_summary.json"),
            (self.p.demos_human, "human_summary.json"),
        ):
            if folder.exists() and not (folder / summary).exists():
                shutil.rmtree(folder)
        self.parallel(
            "generation",
            [
                (
                    "robot_demos",
                    plan.robot_demos_command(self.s, self.p),
                    self.p.demos_robot / "teleop_summary.json",
                ),
                (
                    "human_demos",
                    plan.human_demos_command(self.s, self.p),
                    self.p.demos_human / "human_summary.json",
                ),
            ],
        )

    def convert(self) -> None:
        from dexroam_train.sim.tasks import TASKS

        language = TASKS[self.s.task]().language
        info = Path("meta") / "info.json"
        robot = [
            ("robot", plan.convert_robot_command(self.s, self.p, language), self.p.robot / info)
        ]
        if plan.has_relative_twins(self.s):
            twin = plan.relative_copy(self.p.robot)
            command = plan.convert_robot_command(self.s, self.p, language, relative=True)
            robot.append((twin.name, command, twin / info))
        self.parallel("conversion", robot)
        human = [
            (
                f"human{'' if a is None else '_' + a}",
                plan.convert_human_command(self.s, self.p, a),
                self.p.human(a) / info,
            )
            for a in plan.human_conversions(self.s)
        ]
        for a in plan.relative_conversions(self.s):
            twin = plan.relative_copy(self.p.human(a))
            command = plan.convert_human_command(self.s, self.p, a, relative=True)
            human.append((twin.name, command, twin / info))
        self.parallel("conversion", human)

    def alone(self, phase: str, name: str, command: list[str], done: Path) -> None:
        """A phase of one step, timed as a phase."""
        self.parallel(phase, [(name, command, done)])

    def distribution(self) -> None:
        command = plan.distribution_command(self.s, self.p)
        self.alone(
            "distribution", "human_vs_robot", command, self.p.distribution / "distribution.json"
        )

    def baseline(self) -> None:
        command = plan.replay_command(self.s, self.p)
        self.alone("baseline", "replay", command, self.p.replay / "closed_loop.json")

    def train_and_evaluate(self) -> None:
        jobs = plan.jobs(self.s)
        start = time.perf_counter()

        shared = "training + evaluation"
        before = self.timeline.wall.get(shared, 0.0)

        def one(job: plan.Job) -> None:
            self.step("training", job.name, self._train_command(job), self._trained(job))
            evaluated = self.step(
                "evaluation",
                job.name,
                plan.eval_command(self.s, self.p, job),
                self.p.eval(job) / "closed_loop.json",
            )
            if not evaluated.skipped:  # the report so far: what is measured, what is not yet
                self._set_wall(shared, before + time.perf_counter() - start)
                self.report()

        with ThreadPoolExecutor(max_workers=self.s.workers) as pool:
            for f in [pool.submit(one, job) for job in jobs]:
                f.result()
        self._set_wall(shared, before + time.perf_counter() - start)

    def report(self) -> dict[str, Path]:
        with self._report_lock:
            return write_report(self.s, self.p, self.timeline)

    def _trained(self, job: plan.Job) -> Path:
        return self.p.run(job) / "results.json"

    def _train_command(self, job: plan.Job) -> list[str]:
        """The run's command; a run killed after a checkpoint resumes from it (the trainer's
        `resume=true` with the same settings), one killed before any starts again."""
        command = plan.train_command(self.s, self.p, job)
        run = self.p.run(job)
        if (run / "checkpoints" / "last").exists() and not self._trained(job).exists():
            return [*command, "resume=true"]
        if run.exists() and not self._trained(job).exists():
            shutil.rmtree(run)
        return command

    # ------------------------------------------------------------------ all
    def run(self) -> dict[str, Path]:
        self.p.root.mkdir(parents=True, exist_ok=True)
        (self.p.root / "study_config.json").write_text(json.dumps(asdict(self.s), indent=2))
        self._load_wall()
        self.generate()
        self.convert()
        self.distribution()
        self.baseline()
        self.report()  # the distribution and the baseline, before the first run ends
        self.train_and_evaluate()
        # every phase's wall clock accumulates over the study's invocations; so does the total
        phases = ("generation", "conversion", "distribution", "baseline", "training + evaluation")
        self._set_wall("total", sum(self.timeline.wall.get(k, 0.0) for k in phases))
        return self.report()


def run_study(settings: StudyConfig, root: str | Path) -> dict[str, Path]:
    """Run the study with `settings` (resolved and checked) in `root`; returns the report's
    files."""
    resolved = settings.resolved()
    return StudyRunner(resolved, Path(root).resolve()).run()


def settings_from_node(node: Any) -> StudyConfig:
    """A `StudyConfig` from the composed `study` node (a plain mapping, `_target_` dropped)."""
    from omegaconf import OmegaConf

    d = OmegaConf.to_container(node, resolve=True) if not isinstance(node, dict) else dict(node)
    d.pop("_target_", None)
    return StudyConfig(**d)
