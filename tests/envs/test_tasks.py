import pytest

from sahorizon.envs.tasks import TASKS, get_task


def test_tasks_cover_the_four_robomimic_tasks_with_their_limits():
    assert {n: s.horizon for n, s in TASKS.items()} == {"lift": 400, "can": 400, "square": 400, "tool_hang": 700}


def test_lookup_accepts_robosuite_names():
    assert get_task("PickPlaceCan").name == "can"


def test_unknown_task_suggests_the_closest():
    with pytest.raises(KeyError, match="Did you mean 'square'"):
        get_task("sqare")
