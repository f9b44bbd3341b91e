"""PickPlaceCan: grasp the can from above, carry it over the wall, drop it in its bin quadrant."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from sahorizon.envs.robosuite_env import RobosuiteEnv
from sahorizon.experts.base import (GRIPPER_CLOSED, GRIPPER_OPEN, Expert, Pose, body_pose,
                                    gripper_yaw, top_down)


class CanExpert(Expert):
    task = "can"
    approach_height = 0.10  # above the grasp point
    carry_height = 1.02  # world z of the carry: clears the bins' walls with the can hanging below
    release_height = 0.10  # site height above the bin floor when letting go

    def phases(self, env: RobosuiteEnv, rng: np.random.Generator) -> Iterator[list[np.ndarray]]:
        n = self.noise
        can_pos, _ = body_pose(env, "Can_main")
        # A cylinder: any yaw grasps it; people keep roughly the wrist angle they have.
        yaw = gripper_yaw(self.target.rot) + rng.normal(0.0, 4 * n.grasp_yaw_std)
        rot = top_down(yaw)
        grasp = can_pos + np.r_[rng.normal(0.0, n.grasp_offset_std, 2), 0.01] + self.motion.contact_offset()
        yield from self.approach_and_grasp(grasp, rot, rng)
        up = Pose(np.r_[grasp[:2] + rng.normal(0, 0.01, 2), self.carry_height + rng.uniform(-0.02, 0.03)], rot)
        yield self.move(up, GRIPPER_CLOSED, "transit", via=False)

        target = np.array(env.raw.target_bin_placements[env.raw.object_id], dtype=float)
        target[:2] += rng.uniform(-0.03, 0.03, 2)  # anywhere well inside the quadrant
        carry_yaw = yaw + rng.normal(0.0, 0.3)
        over = Pose(np.r_[target[:2], self.carry_height + rng.uniform(-0.02, 0.03)], top_down(carry_yaw))
        yield self.move(over, GRIPPER_CLOSED, "transit")
        drop = Pose(np.r_[target[:2], target[2] + self.release_height + rng.uniform(0.0, 0.03)],
                    over.rot)
        yield self.move(drop, GRIPPER_CLOSED, "contact")
        yield self.grip(GRIPPER_OPEN, steps=int(rng.integers(6, 10)))
        yield self.move(Pose(drop.pos + [0, 0, 0.12], drop.rot), GRIPPER_OPEN, "transit", via=False)
        yield self.grip(GRIPPER_OPEN, steps=20)
