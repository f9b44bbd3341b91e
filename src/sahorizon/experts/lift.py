"""Lift: grasp the cube from above and raise it."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from sahorizon.envs.robosuite_env import RobosuiteEnv
from sahorizon.experts.base import (GRIPPER_CLOSED, Expert, Pose, body_pose,
                                    gripper_yaw, top_down, wrap_yaw)


class LiftExpert(Expert):
    task = "lift"
    approach_height = 0.08  # m above the grasp point where transit ends and contact begins
    lift_height = 0.12

    def phases(self, env: RobosuiteEnv, rng: np.random.Generator) -> Iterator[list[np.ndarray]]:
        n = self.noise
        cube_pos, cube_rot = body_pose(env, "cube_main")
        # The cube is symmetric under quarter turns: take the grasp yaw nearest the current one.
        yaw = wrap_yaw(cube_rot.as_euler("xyz")[2], gripper_yaw(self.target.rot), np.pi / 2)
        yaw += rng.normal(0.0, n.grasp_yaw_std)
        offset = np.r_[rng.normal(0.0, n.grasp_offset_std, 2), 0.0]
        grasp = cube_pos + offset + np.array([0.0, 0.0, 0.002]) + self.motion.contact_offset()
        rot = top_down(yaw)
        yield from self.approach_and_grasp(grasp, rot, rng)
        lift = Pose(grasp + [rng.normal(0, 0.02), rng.normal(0, 0.02), self.lift_height], rot)
        yield self.move(lift, GRIPPER_CLOSED, "transit", via=False)
        yield self.grip(GRIPPER_CLOSED, steps=20)
