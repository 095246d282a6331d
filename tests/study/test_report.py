"""The study's report pools seeds per cell and reads its verdict from the intervals."""

from __future__ import annotations

from dexroam_train.study.report import Cell, verdict


def cell(recipe: str, budget: int, k: int, n: int = 20) -> Cell:
    return Cell(recipe, budget, None, k, n, {0: k / n}, 0.5)


def test_better_only_when_the_intervals_separate():
    lines = verdict([cell("robot_only", 5, 2), cell("cotrain", 5, 17)], [5])
    assert "Cotrain 85%" in lines[0] and "better than Robot-only 10%" in lines[0]
    lines = verdict([cell("robot_only", 5, 8), cell("cotrain", 5, 11)], [5])
    assert "not measurably different from" in lines[0]
    lines = verdict([cell("robot_only", 5, 18), cell("pretrain_ft", 5, 3)], [5])
    assert "worse than" in lines[0]


def test_the_paper_claim_compares_with_twice_the_robot_demos():
    cells = [
        cell("robot_only", 5, 4),
        cell("cotrain", 5, 12),
        cell("robot_only", 10, 13),
        cell("cotrain", 10, 15),
    ]
    lines = verdict(cells, [5, 10])
    claim = [line for line in lines if "claim" in line]
    assert len(claim) == 1 and "10 robot demos alone (65%)" in claim[0]
    assert "intervals overlap" in claim[0]
    assert not [line for line in lines if "careful" in line]


def test_the_claim_says_which_side_and_flags_a_robot_only_that_drops_with_more_demos():
    cells = [
        cell("robot_only", 5, 2),
        cell("pretrain_ft", 5, 9),
        cell("robot_only", 10, 0),
    ]
    lines = verdict(cells, [5, 10])
    claim = [line for line in lines if "claim" in line]
    assert "do not overlap: above 10 robot demos alone" in claim[0]
    careful = [line for line in lines if "careful" in line]
    assert len(careful) == 1 and "with 10 robot demos (0%) than with 5 (10%)" in careful[0]


def test_pooled_rate_and_interval():
    c = Cell("cotrain", 5, None, 7, 20, {0: 0.3, 1: 0.4}, 0.6)
    lo, hi = c.ci95
    assert c.rate == 0.35 and 0.15 < lo < 0.2 and 0.55 < hi < 0.6


def test_the_replay_reference_is_read_and_drawn(tmp_path):
    import json

    from dexroam_train.study import plan
    from dexroam_train.study.config import StudyConfig
    from dexroam_train.study.report import plot, replay_baseline

    p = plan.Paths(tmp_path)
    assert replay_baseline(p) is None  # not evaluated (yet): no reference line
    p.replay.mkdir(parents=True)
    (p.replay / "closed_loop.json").write_text(
        json.dumps({"successes": 6, "episodes": 10, "mean_progress": 0.65})
    )
    ref = replay_baseline(p)
    assert (ref.successes, ref.episodes, ref.rate) == (6, 10, 0.6)
    assert ref.ci95[0] < 0.6 < ref.ci95[1]
    s = StudyConfig(size="smoke").resolved()
    png = plot([Cell("robot_only", 1, None, 1, 2, {0: 0.5}, 0.5)], s, tmp_path / "p.png", ref)
    assert png.stat().st_size > 10_000
