"""The study's runner continues a killed study: a finished step is skipped, a training run killed
after a checkpoint resumes from it, one killed before any checkpoint starts again."""

from __future__ import annotations

import sys

import pytest

from dexroam_train.study import plan
from dexroam_train.study.config import StudyConfig
from dexroam_train.study.runner import StudyRunner


def runner(tmp_path) -> StudyRunner:
    return StudyRunner(StudyConfig(size="smoke").resolved(), tmp_path, say=lambda line: None)


def test_a_killed_run_resumes_from_its_checkpoint_or_starts_again(tmp_path):
    r = runner(tmp_path)
    job = plan.Job("cotrain", 1, 0)
    assert "resume=true" not in r._train_command(job)  # never started
    (r.p.run(job) / "checkpoints" / "last").mkdir(parents=True)
    assert r._train_command(job)[-1] == "resume=true"
    (r.p.run(job) / "checkpoints" / "last").rmdir()
    (r.p.run(job) / "train_config.yaml").write_text("x")  # killed before its first checkpoint
    assert "resume=true" not in r._train_command(job) and not r.p.run(job).exists()


def test_a_finished_step_is_skipped_and_a_failed_one_names_its_log(tmp_path):
    r = runner(tmp_path)
    done = tmp_path / "done.json"
    done.write_text("{}")
    assert r.step("phase", "skipped", [sys.executable, "-c", "raise SystemExit(3)"], done).skipped
    try:
        r.step("phase", "fails", [sys.executable, "-c", "print('boom'); raise SystemExit(3)"], None)
    except RuntimeError as e:
        assert "phase fails failed (exit 3)" in str(e) and "boom" in str(e)
        assert str(tmp_path / "logs" / "phase" / "fails.log") in str(e)
    else:
        raise AssertionError("a failing step must raise")


def test_a_continued_study_keeps_the_time_its_earlier_steps_took(tmp_path):
    first = runner(tmp_path)
    done = tmp_path / "done.txt"
    command = [sys.executable, "-c", f"open({str(done)!r}, 'w').write('x')"]
    first.parallel("generation", [("robot_demos", command, done)])
    ran = first.timeline.steps[-1]
    assert not ran.skipped and ran.seconds > 0
    wall = first.timeline.wall["generation"]
    # the same study started again: the step is skipped but keeps its seconds, and the phase's
    # wall clock adds this invocation's (near zero) to the first one's
    again = runner(tmp_path)
    again._load_wall()
    again.parallel("generation", [("robot_demos", command, done)])
    skipped = again.timeline.steps[-1]
    assert skipped.skipped and skipped.seconds == pytest.approx(ran.seconds, abs=1e-3)
    assert again.timeline.wall["generation"] >= wall
    assert again.timeline.by_phase()["generation"]["cpu_seconds"] == pytest.approx(
        ran.seconds, abs=1e-3
    )
