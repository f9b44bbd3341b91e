"""NutAssemblySquare: grasp the square nut by its handle and lower it over the square peg."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from sahorizon.envs.robosuite_env import RobosuiteEnv
from sahorizon.experts.base import (GRIPPER_CLOSED, GRIPPER_OPEN, Expert, Pose, body_pose,
                                    gripper_yaw, hand_for_object, object_in_hand, top_down,
                                    wrap_yaw)


class SquareExpert(Expert):
    task = "square"
    approach_height = 0.08
    carry_height = 1.10  # world z while carrying: the peg's top is at 0.95 and the arm sags
    hover_above_peg = 0.035  # nut centre above the peg top before the insertion
    grasp_attempts = 2
    insert_depth = 0.06  # how far below the peg top the nut centre is lowered

    def _grasp(self, env: RobosuiteEnv, rng: np.random.Generator) -> Iterator[list[np.ndarray]]:
        n = self.noise
        handle = env.site_pos("SquareNut_handle_site")
        # Fingers close along the gripper's x-axis: put it across the handle (the nut's y-axis).
        _, nut_rot = body_pose(env, "SquareNut_main")
        nut_yaw = nut_rot.as_euler("xyz")[2]
        yaw = wrap_yaw(nut_yaw + np.pi / 2, gripper_yaw(self.target.rot), np.pi)
        yaw += rng.normal(0.0, n.grasp_yaw_std)
        yield self.move(Pose(handle + [0, 0, self.approach_height + rng.uniform(-0.02, 0.03)],
                             top_down(yaw)), GRIPPER_OPEN, "transit")
        # Re-read the handle: the nut may have settled while the arm approached.
        handle = env.site_pos("SquareNut_handle_site")
        along = np.array([np.cos(nut_yaw), np.sin(nut_yaw), 0.0])
        grasp = handle + along * rng.uniform(-0.006, 0.006) + self.motion.contact_offset()
        yield self.move(Pose(grasp + [0, 0, 0.02], top_down(yaw)), GRIPPER_OPEN, "contact")
        yield self.move(Pose(grasp, top_down(yaw)), GRIPPER_OPEN, "contact")
        yield self.grip(GRIPPER_CLOSED, steps=int(rng.integers(8, 12)))
        up = Pose(np.r_[grasp[:2], self.carry_height + rng.uniform(-0.02, 0.02)], top_down(yaw))
        yield self.move(up, GRIPPER_CLOSED, "transit", via=False)

    def phases(self, env: RobosuiteEnv, rng: np.random.Generator) -> Iterator[list[np.ndarray]]:
        for _ in range(self.grasp_attempts):
            yield from self._grasp(env, rng)
            if body_pose(env, "SquareNut_main")[0][2] > env.raw.table_offset[2] + 0.08:
                break  # lifted; otherwise let go and try again, as a person would
            yield self.grip(GRIPPER_OPEN, steps=8)

        peg_pos, _ = body_pose(env, "peg1")
        peg_top = peg_pos[2] + 0.1
        nut_in_hand = object_in_hand(env, "SquareNut_main")
        _, nut_rot = body_pose(env, "SquareNut_main")
        # The square peg accepts the nut at any quarter turn: take the one nearest to now.
        goal_rot = Rotation.from_euler("z", wrap_yaw(0.0, nut_rot.as_euler("xyz")[2], np.pi / 2))
        over = hand_for_object(nut_in_hand, Pose(np.r_[peg_pos[:2], self.carry_height + rng.uniform(-0.01, 0.01)],
                                                 goal_rot))
        yield self.move(over, GRIPPER_CLOSED, "transit")
        yield self.grip(GRIPPER_CLOSED, steps=int(rng.integers(6, 9)))
        nut_in_hand = object_in_hand(env, "SquareNut_main")
        hover = hand_for_object(nut_in_hand, Pose(np.r_[peg_pos[:2], peg_top + self.hover_above_peg], goal_rot))
        yield self.move(hover, GRIPPER_CLOSED, "contact")
        # Near contact people look again and correct: servo the nut's true centre over the peg
        # (this also absorbs the controller's steady-state lag under a tilted wrist).
        for _ in range(3):
            nut_pos, _ = body_pose(env, "SquareNut_main")
            error = np.r_[peg_pos[:2] - nut_pos[:2], 0.0]
            if np.linalg.norm(error) < 0.002:
                break
            hover = Pose(hover.pos + error, hover.rot)
            yield self.move(hover, GRIPPER_CLOSED, "contact")
        down = Pose(hover.pos - [0, 0, self.hover_above_peg + self.insert_depth], hover.rot)
        yield self.move(down, GRIPPER_CLOSED, "contact", speed=0.06)
        yield self.grip(GRIPPER_OPEN, steps=int(rng.integers(6, 10)))
        yield self.move(Pose(down.pos + [0, 0, 0.1], down.rot), GRIPPER_OPEN, "transit", via=False)
        yield self.grip(GRIPPER_OPEN, steps=20)
