"""ToolHang expert: the frame-assembly half of the task.

The wrench-hanging half does not succeed yet on any measured seed (0/10 on seeds 0..9; the
reach/collision findings are in the module docstring of ``sahorizon.experts.tool_hang``), so
there is no full-task success test here; this checks the half that works.
"""

import numpy as np
import pytest

from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv
from sahorizon.experts.tool_hang import ToolHangExpert


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 5])
def test_tool_hang_expert_assembles_frame(seed):
    env = RobosuiteEnv(EnvConfig("tool_hang"))
    try:
        rng = np.random.default_rng([seed, 1])
        obs = env.reset(seed)
        # ~320 steps covers grasp, stand-up, insertion, release and backing off the frame.
        for k, action in enumerate(ToolHangExpert().actions(env, obs, rng)):
            assert action.shape == (7,) and np.all(np.isfinite(action))
            env.step(action)
            if k + 1 >= 320:
                break
        assert env.raw._check_frame_assembled(), "frame not standing in the mount after release"
    finally:
        env.close()
