import pytest

from sahorizon.tasks import TASKS, TaskPreset, get_task, obs_layout, quaternion_starts


def test_tasks_cover_the_four_robomimic_tasks_with_their_limits():
    assert {n: s.horizon for n, s in TASKS.items()} == {"lift": 400, "can": 400, "square": 400, "tool_hang": 700}


def test_lookup_accepts_robosuite_names():
    assert get_task("PickPlaceCan").name == "can"


def test_unknown_task_suggests_the_closest():
    with pytest.raises(KeyError, match="did you mean 'square'"):
        get_task("sqare")


def test_one_table_holds_presets_disturbed_objects_and_expert_truth():
    presets = {n: (s.preset.pred_horizon, s.preset.exec_horizon, s.preset.steps) for n, s in TASKS.items()}
    assert presets == {"lift": (32, 16, 3000), "can": (32, 16, 6000), "square": (64, 32, 10000),
                       "tool_hang": (64, 32, 10000)}
    assert {n: s.object_joint for n, s in TASKS.items()} == {
        "lift": "cube_joint0", "can": "Can_joint0", "square": "SquareNut_joint0", "tool_hang": "tool_joint0"}
    assert [n for n, s in TASKS.items() if s.expert_truth] == ["lift", "can"]


@pytest.mark.parametrize("bad", [{"exec_horizon": 0}, {"exec_horizon": 33}, {"steps": 0}])
def test_preset_is_validated(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        TaskPreset(**{"pred_horizon": 32, "exec_horizon": 16, "steps": 100, **bad})


def test_obs_layout_reads_the_object_vector_by_the_task_table():
    assert obs_layout("object", 10, "lift") == [("pos", 3), ("quat", 4), ("pos", 3)]
    assert obs_layout("object", 14, "can") == [("pos", 3), ("quat", 4), ("pos", 3), ("quat", 4)]
    assert obs_layout("object", 9, "lift") == [("other", 9)]  # width mismatch: no guessing
    assert obs_layout("robot0_eef_quat", 4, None) == [("quat", 4)]
    assert obs_layout("object", 44, "tool_hang")[-2:] == [("other", 1), ("other", 1)]


def test_quaternion_starts_in_the_object_vector_and_quat_keys():
    dims = {"object": 14, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}
    assert quaternion_starts(dims, "square") == (("object", 3), ("object", 10), ("robot0_eef_quat", 0))
    assert quaternion_starts({**dims, "object": 10}, "lift") == (("object", 3), ("robot0_eef_quat", 0))
    assert quaternion_starts({"object": 44}, "tool_hang") == tuple(("object", s) for s in (3, 10, 17, 24, 31, 38))
    assert quaternion_starts({"robot0_eef_pos": 3}, "can") == () == quaternion_starts({"object": 14}, None)
