"""ToolHang expert: the whole task (frame stood in its mount, wrench hooked onto the bar and let
go), within robomimic's 700-step limit. One seed here (an episode is ~600 steps); the success rate
over 50 seeds is measured by ``benchmarks/expert_success.py --task tool_hang``.
"""

import numpy as np
import pytest

from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv
from sahorizon.experts.tool_hang import ToolHangExpert


@pytest.mark.slow
def test_tool_hang_expert_assembles_the_frame_and_hangs_the_tool():
    env = RobosuiteEnv(EnvConfig("tool_hang"))
    try:
        seed = 3
        rng = np.random.default_rng([seed, 1])
        obs = env.reset(seed)
        assembled_at = hung_at = None
        for k, action in enumerate(ToolHangExpert().actions(env, obs, rng), 1):
            assert action.shape == (7,) and np.all(np.isfinite(action))
            step = env.step(action)
            if assembled_at is None and env.raw._check_frame_assembled():
                assembled_at = k
            if step.success:
                hung_at = k
                break
            if k >= env.max_steps:
                break
        assert assembled_at is not None, "the frame never stood in the mount"
        assert hung_at is not None, f"the tool was not hung within {env.max_steps} steps (frame assembled at {assembled_at})"
        assert assembled_at < hung_at <= env.max_steps
    finally:
        env.close()
