import json

import numpy as np
import pytest

from dexroam_train.eval import task_completion as tc


def test_paper_tasks_and_weights_are_configured():
    specs = tc.load_task_specs()
    assert list(specs) == [
        "pick_chips_can",
        "pour_water",
        "throw_trash",
        "deliver_fruit",
        "push_chair_close_laptop",
    ]
    assert [m.weight for m in specs["pour_water"].milestones] == [0.1, 0.2, 0.2, 0.2, 0.3]
    assert [m.weight for m in specs["throw_trash"].milestones] == [0.2, 0.2, 0.2, 0.3, 0.1]
    for s in specs.values():
        assert len(s.milestones) == 5
        assert sum(m.weight for m in s.milestones) == pytest.approx(1.0)


def test_tcs_of_given_logs(tmp_path):
    specs = tc.load_task_specs()
    # Pour Water: reach (0.1) + grasp (0.2) + lift (0.2), no move, no pour -> 0.5, not success
    (tmp_path / "a.json").write_text(
        json.dumps(
            {
                "task": "pour_water",
                "strategy": "cotrain",
                "policy": "groot",
                "trial": 1,
                "milestones": ["reach_container", "stable_grasp", "lift_5cm"],
            }
        )
    )
    # Throw Trash by display name, flags mapping: all but the last milestone -> 0.9; success is
    # the last milestone by default, so not a success
    (tmp_path / "b.json").write_text(
        json.dumps(
            {
                "task": "Throw Trash",
                "strategy": "cotrain",
                "policy": "groot",
                "milestones": {
                    "hand_in_envelope": True,
                    "stable_grasp": True,
                    "base_to_bin": True,
                    "release_into_bin": True,
                    "bin_undisturbed": False,
                },
            }
        )
    )
    # CSV with one 0/1 column per milestone + explicit success, and a ';' list row
    (tmp_path / "c.csv").write_text(
        "task,strategy,policy,trial,move_to_table,hand_in_envelope,stable_grasp,lift_and_hold,place_in_basket\n"
        "pick_chips_can,robot_only,groot,1,1,1,1,1,1\n"
        "pick_chips_can,robot_only,groot,2,1,1,0,0,0\n"
    )
    (tmp_path / "d.csv").write_text(
        "task,strategy,policy,milestones,success\n"
        "pour_water,cotrain,groot,reach_container;stable_grasp;lift_5cm;move_to_target;pour,\n"
    )
    trials = tc.read_logs([tmp_path], specs)
    by = {(t.task, t.trial, t.source.split("/")[-1][:1]): t for t in trials}
    assert by[("pour_water", "1", "a")].tcs == pytest.approx(0.5)
    assert not by[("pour_water", "1", "a")].success
    assert by[("throw_trash", "", "b")].tcs == pytest.approx(0.9)
    assert by[("pick_chips_can", "1", "c")].tcs == pytest.approx(1.0)
    assert by[("pick_chips_can", "1", "c")].success
    assert by[("pick_chips_can", "2", "c")].tcs == pytest.approx(0.4)
    assert (
        by[("pour_water", "", "d")].tcs == pytest.approx(1.0)
        and by[("pour_water", "", "d")].success
    )

    rows = {(r["task"], r["strategy"]): r for r in tc.summarize(trials)}
    pick = rows[("pick_chips_can", "robot_only")]
    assert pick["trials"] == 2 and pick["sr"] == 0.5 and pick["tcs"] == pytest.approx(0.7)
    assert pick["tcs_std"] == pytest.approx(np.std([1.0, 0.4], ddof=1))
    pour = rows[("pour_water", "cotrain")]
    assert pour["sr"] == 0.5 and pour["tcs"] == pytest.approx(0.75)
    assert pour["milestone_rates"] == [1.0, 1.0, 1.0, 0.5, 0.5]
    png = tc.plot_bars(tc.summarize(trials), tmp_path / "bars.png", specs)
    assert png.stat().st_size > 10_000
    assert "Pick Chips Can" in tc.format_table(tc.summarize(trials), specs)


def test_ordered_scoring_and_explicit_success():
    specs = tc.load_task_specs()
    rec = {
        "task": "deliver_fruit",
        "strategy": "s",
        "milestones": [True, False, True, True, True],
        "success": "yes",
    }
    assert tc.make_trial(rec, specs, "x").tcs == pytest.approx(0.8)
    assert tc.make_trial(rec, specs, "x", ordered=True).tcs == pytest.approx(0.2)
    assert tc.make_trial(rec, specs, "x").success
    assert tc.make_trial(
        {**rec, "milestones": 3, "success": None}, specs, "x"
    ).tcs == pytest.approx(0.6)


def test_default_success_needs_every_milestone_up_to_the_goal():
    specs = tc.load_task_specs()
    only_last = tc.make_trial(
        {"task": "throw_trash", "strategy": "s", "milestones": ["bin_undisturbed"]}, specs, "x"
    )
    assert only_last.tcs == pytest.approx(0.1) and not only_last.success
    gap = tc.make_trial(
        {"task": "deliver_fruit", "strategy": "s", "milestones": [True, False, True, True, True]},
        specs,
        "x",
    )
    assert not gap.success  # 0.8 TCS, but the basket was never lifted 5 cm
    full = tc.make_trial({"task": "throw_trash", "strategy": "s", "milestones": 5}, specs, "x")
    assert full.success and full.tcs == pytest.approx(1.0)


def test_bad_logs_name_the_file_and_field(tmp_path):
    specs = tc.load_task_specs()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"task": "pour_water", "strategy": "s", "milestones": ["fly"]}))
    with pytest.raises(ValueError, match=r"bad.json.*unknown milestones \['fly'\]"):
        tc.read_logs([bad], specs)
    bad.write_text(json.dumps({"task": "juggle", "strategy": "s", "milestones": []}))
    with pytest.raises(KeyError, match="unknown task 'juggle'"):
        tc.read_logs([bad], specs)
    csvf = tmp_path / "bad.csv"
    csvf.write_text("task,strategy,milestones\npour_water,,reach_container\n")
    with pytest.raises(KeyError, match=r"bad.csv: line 2: field 'strategy' missing"):
        tc.read_logs([csvf], specs)
    with pytest.raises(ValueError, match="sum to"):
        (tmp_path / "t.yaml").write_text("x:\n  milestones:\n    - {id: a, weight: 0.5}\n")
        tc.load_task_specs(tmp_path / "t.yaml")
