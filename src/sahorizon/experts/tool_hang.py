"""ToolHang: stand the hook frame up in the stand's mount, then hang the wrench on its hook.

Geometry that shapes the plan (robosuite 1.5, ``environments/manipulation/tool_hang.py``):

* The frame lies flat; its vertical rod (with the grip and the cone tip) must go tip-down into a
  1.0 cm square hole (the rod is 0.75 cm square) almost to the bottom of the 15 cm mount.
* The wrench's hole must go over the end of the frame's horizontal bar, past a 1.2 cm nub on top
  of the bar's end, and be left hanging there without the gripper. Its collision shape is an
  octagon of boxes 19.4 mm across flats, the bar's end with the nub 19.5 mm tall: it cannot be
  slid straight on (see the session 21 findings below), so it is hooked on.

The strategy (session 21; measured with ``benchmarks/expert_success.py --task tool_hang --episodes 50``:
50/50 on seeds 0..49, mean length 625 of the 700 steps):

* The hook is assembled pointing -y (``hook_yaw``), towards the side where the wrench lies. The frame
  is grasped with the approach turned 50 degrees from top-down about ``z x d_tip`` (``frame_tilt``), so
  that once the frame stands the hand points down and back at 40 degrees from vertical, well inside
  every joint's range.
* The wrench is grasped with the approach tilted 30 degrees towards its ring end (``tool_tilt``), which
  keeps the forearm off the standing frame; while the wrench is held at the bar the hand points +y.
* Hooking on, as a person would: the ring pitched 50 degrees top-first (``ring_pitch``) is lined up
  off the bar's end with its centre 14 mm above the bar's centre line (``ring_over``; its top boxes
  clear the nub), moved in until the top's inner face is past the nub (``pivot_along``) while the
  bottom is still off the end, lowered until the top rests just above the bar, swung upright about
  that point (the bottom passes under the bar's end), slid along the bar and let go. The
  settle-and-correct step before it (``corrections``) puts the ring within about a millimetre, and
  every later waypoint keeps that correction.

Findings before that strategy (seed 0 unless noted; hook +x, the straight threading):

* Hook +x, 30 degree tilt (the defaults): grasp is clear of the frame, but the hang pose is at the
  edge of reach (joints 2 and 4 near their limits); the ring stalls about 1.5 cm outside the end.
  At 45-65 degrees the forearm knocks the frame round in the mount while grasping the wrench.
* Hook -x (``hook_yaw = pi``): the frame phase works unchanged (seeds 0..2, hand pointing +y at
  insertion). The hang pose is unreachable at 30-50 degrees of tilt (joint 6 at its upper limit,
  the hand too close to the base) but is reached within 5 mm at 65 degrees. There, though,
  ``robot0_link5`` touches the frame's grip while grasping the wrench (the frame turns about 20
  degrees) and at 65 degrees the hand touches the hook's nub while threading. Shifting the grasp
  3 cm towards the far hole does not clear link 5.
* Hook +y: the frame phase fails with the top-down frame grasp (the wrist runs into joint 5's
  limit whichever way round the fingers close). Hook -y needs a tilted frame grasp (untested).
* Re-placing the wrench turned before the grasp (simulated only, by turning it at reset, hook +x,
  50-65 degree tilt): turned +116 degrees (ring end towards the robot) the tilted grasp is out of
  reach (joint 6 at its upper limit near the table); turned -90 degrees (ring end towards +x)
  likewise (hand pointing back at the robot, joint 2 near its limit).
* In every case the wrist must stay on the side of the ring away from the frame: the hand leans
  towards the ring end (``tool_hole1``) in the grasp, and after the natural pitch to hanging it
  ends up on the side where the far hole pointed on the table, so the table orientation of the
  wrench (ring end towards +y) favours a hook pointing about -y.

Session 21, how the strategy was found (seed 0 unless noted; scratch scripts, not in the tree):

* Hook -y (``hook_yaw = -pi/2``) with the frame grasp tilted: ``top_down(yaw)`` turned by -50 degrees
  about ``z x d_tip`` (``d_tip`` the rod's tip direction on the table), so that after standing the
  frame up the hand points down and back at 40 degrees from vertical instead of horizontally at
  the robot. The frame is assembled on 10/10 seeds (0..9), every joint at least 0.34 rad inside
  its range. Hook +y needs a steeper tilt (-70 degrees assembles seed 0; -25 and -50 run joints 4-5
  into their limits) and then the hand touches the frame's bar in the table grasp and its grip when
  backing off.
* With hook -y the tool grasp tilted +30 degrees (the default) sweeps ``robot0_link5`` into the bar
  during the descent to the wrench and turns the frame in the mount; tilted -30 degrees (towards the
  ring end) nothing touches the frame, the hang pose is reached with the hand pointing +y, margins
  >= 0.41 rad, and the ring lines up 30 mm before the bar's end within 1.5 mm sideways.
* **Why the ring stalls at the bar's end (every variant so far):** the ring's collision geometry is
  eight boxes whose inner faces are 9.7 mm from its centre (``tool_hole1_hc_*``: centres at 12.9 mm,
  half-thickness 3.2 mm), an octagon 19.4 mm across flats, while the bar's end plus the nub on top
  of it is 7.5 mm wide and 19.5 mm tall (bar 7.5 mm square, ``frame_hook_frame`` 12 mm above it,
  7.5 mm long). Threading straight along the bar is a press fit: no ring height clears both. A
  ring pitched top-first (35 degrees tried) meets the nub with the top boxes' inner corners (the
  boxes are 7 mm thick along the ring's axis), and at the pitch where the top could pass the nub
  before the bottom reaches the bar's end (about 50 degrees) the pitched ring's opening (about 7 mm)
  no longer fits the bar. Hence the hook-on motion above: pitched to pass the nub, then swung
  upright about the ring's top while its bottom passes under the bar's end (4/4 on seeds 0..3 in
  the scratch version, then 10/10 in this module).

The tool phase first returns the hand to a top-down pose over the wrench: without it, after a
hook -x insertion the arm stays wrist-flipped and the tilted grasp is not reached.

Each precise step reads the true state, computes the object's pose in the gripper frame
(``T_obj_in_grip``) and commands ``T_grip = T_obj_goal @ inv(T_obj_in_grip)``; before each
insertion the expert settles and corrects the command by the measured error of the object's key
point (an operator watching the tip line up with the hole), since the OSC tracks with a small
steady-state offset under load.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from sahorizon.envs.robosuite_env import RobosuiteEnv
from sahorizon.experts.base import GRIPPER_CLOSED, GRIPPER_OPEN, Expert, Pose, body_pose, gripper_site_pose, top_down

UP = np.array([0.0, 0.0, 1.0])


def _frame_rot(z_axis: np.ndarray, x_axis: np.ndarray) -> Rotation:
    """Rotation whose columns are ``x``, ``z × x``, ``z`` (``z`` normalised, ``x`` made orthogonal)."""
    z = np.asarray(z_axis, float) / np.linalg.norm(z_axis)
    x = np.asarray(x_axis, float) - np.dot(x_axis, z) * z
    x /= np.linalg.norm(x)
    return Rotation.from_matrix(np.stack([x, np.cross(z, x), z], axis=1))


def _in_grip(env: RobosuiteEnv, pos: np.ndarray, rot: Rotation) -> tuple[np.ndarray, Rotation]:
    """A world pose expressed in the gripper-site frame."""
    grip = gripper_site_pose(env)
    g_pos, g_rot = grip.pos, grip.rot
    return g_rot.inv().apply(pos - g_pos), g_rot.inv() * rot


def _grip_for(obj_pos: np.ndarray, obj_rot: Rotation, rel: tuple[np.ndarray, Rotation]) -> Pose:
    """Gripper pose that puts an object held at ``rel`` (its pose in the grip) at the given pose."""
    rel_pos, rel_rot = rel
    g_rot = obj_rot * rel_rot.inv()
    return Pose(obj_pos - g_rot.apply(rel_pos), g_rot)


class ToolHangExpert(Expert):
    task = "tool_hang"
    # frame
    frame_grip_local = np.array([0.04375, 0.0, 0.05625])  # grip centre in the frame body
    hook_yaw = -np.pi / 2  # world direction the assembled hook's bar points (-y: towards the wrench's side)
    frame_tilt = np.radians(-50)  # frame grasp turned from top-down about z x d_tip (hand down and back once standing)
    frame_lift_height = 1.06  # world z of the gripper after picking the frame up
    insert_clearance = 0.025  # tip above the mount's rim before going in
    insert_depth = 0.006  # tip height above the stand's base plate at the end of the insertion
    insert_speed = (0.03, 0.045)  # m/s, slow: 1.25 mm of play in a 15 cm deep hole
    # tool
    tool_tilt = np.radians(-30)  # grasp approach tilted from vertical along the handle (towards the ring end)
    tool_grasp_shift = 0.0  # grasp point along the handle from the grip's centre, towards the small end
    # hooking the ring on (see the docstring): pitched top-first over the nub, lowered, swung upright
    ring_pitch = np.radians(50)  # ring's top leaning inward along the bar while it passes the nub
    ring_over = 0.014  # ring centre above the bar's centre line while its top passes over the nub
    ring_inner = 0.0097  # the ring's collision octagon: inner faces' distance from its centre
    pivot_along = 0.012  # where the ring's top rests (past the bar's end) while it swings upright
    line_up = 0.03  # ring centre before the bar's end when lined up
    thread_in = (0.015, 0.03)  # how far past the bar's end the upright ring is slid
    pivot_steps = 2
    corrections = 3

    # ------------------------------------------------------------------ helpers
    def _settle_and_correct(self, env: RobosuiteEnv, rng: np.random.Generator, key, target_pos: np.ndarray,
                            target_rot: Rotation | None, obj_rot, gripper: float) -> Iterator[list[np.ndarray]]:
        """Hold, measure the key point's error, shift the command by it; a few times."""
        for _ in range(self.corrections):
            yield self.grip(gripper, steps=int(rng.integers(6, 10)))
            err = target_pos - key()
            pos = self.target.pos + err
            rot = self.target.rot
            if target_rot is not None:
                rot = (target_rot * obj_rot().inv()) * rot
            yield self.move(Pose(pos, rot), gripper, "contact", speed=0.05)

    # ------------------------------------------------------------------ phases
    def phases(self, env: RobosuiteEnv, rng: np.random.Generator) -> Iterator[list[np.ndarray]]:
        yield from self._frame_phases(env, rng)
        yield from self._tool_phases(env, rng)

    def _frame_phases(self, env: RobosuiteEnv, rng: np.random.Generator) -> Iterator[list[np.ndarray]]:
        n = self.noise
        f_pos, f_rot = body_pose(env, "frame_root")
        yaw = self._frame_yaw(f_rot) + rng.normal(0.0, 0.5 * n.grasp_yaw_std)
        grasp = f_pos + f_rot.apply(self.frame_grip_local)
        rot = self._frame_grasp_rot(env, yaw)
        approach = rot.apply([0.0, 0.0, 1.0])
        above = Pose(grasp - approach * (0.12 + rng.uniform(-0.02, 0.03)) + [0.0, 0.0, 0.03], rot)
        yield self.move(above, GRIPPER_OPEN, "transit")

        # Now that the frame has settled on the table, plan the grasp from where it lies.
        f_pos, f_rot = body_pose(env, "frame_root")
        yaw = self._frame_yaw(f_rot) + rng.normal(0.0, 0.5 * n.grasp_yaw_std)
        along = f_rot.apply([0.0, 0.0, 1.0]) * rng.normal(0.0, n.grasp_offset_std)
        grasp = f_pos + f_rot.apply(self.frame_grip_local) + along + self.motion.contact_offset()
        grasp[2] += 0.004
        rot = self._frame_grasp_rot(env, yaw)
        approach = rot.apply([0.0, 0.0, 1.0])
        yield self.move(Pose(grasp - approach * 0.04, rot), GRIPPER_OPEN, "contact")
        yield self.move(Pose(grasp, rot), GRIPPER_OPEN, "contact")
        yield self.grip(GRIPPER_CLOSED, steps=int(rng.integers(8, 12)))
        lift = Pose(np.r_[grasp[:2] + rng.normal(0, 0.01, 2), self.frame_lift_height + rng.uniform(-0.02, 0.02)],
                    rot)
        yield self.move(lift, GRIPPER_CLOSED, "transit", via=False)

        # Frame in hand: stand it up over the mount (hook along hook_yaw, tip down).
        hole = self._hole_center(env)
        hook = np.array([np.cos(self.hook_yaw), np.sin(self.hook_yaw), 0.0])
        goal_rot = _frame_rot(UP, -hook)  # frame z up, frame x = -hook direction
        rim = hole[2]
        rel = self._frame_rel(env)
        tip_local = self._frame_tip_local(env)
        over = np.r_[hole[:2], rim + self.insert_clearance + 0.05 + rng.uniform(0.0, 0.03)]
        yield self.move(self._frame_goal(over, goal_rot, rel, tip_local), GRIPPER_CLOSED, "transit")
        pre = np.r_[hole[:2], rim + self.insert_clearance]
        yield self.move(self._frame_goal(pre, goal_rot, rel, tip_local), GRIPPER_CLOSED, "contact")
        yield from self._settle_and_correct(
            env, rng, lambda: env.site_pos("frame_tip_site"), pre, goal_rot,
            lambda: body_pose(env, "frame_root")[1], GRIPPER_CLOSED)

        # Straight down into the mount.
        base_top = self._base_top(env)
        depth = base_top + self.insert_depth - env.site_pos("frame_tip_site")[2]
        down = Pose(self.target.pos + [0.0, 0.0, depth], self.target.rot)
        yield self.move(down, GRIPPER_CLOSED, "contact", speed=rng.uniform(*self.insert_speed))
        yield self.grip(GRIPPER_OPEN, steps=int(rng.integers(8, 12)))
        # Back the hand off the grip along its approach axis, then up and away.
        approach = self.target.rot.apply([0.0, 0.0, 1.0])
        back = Pose(self.target.pos - approach * rng.uniform(0.07, 0.09), self.target.rot)
        yield self.move(back, GRIPPER_OPEN, "contact", speed=0.15)
        clear = Pose(back.pos + np.r_[rng.normal(0.0, 0.015, 2), 0.16 + rng.uniform(0.0, 0.04)], back.rot)
        yield self.move(clear, GRIPPER_OPEN, "transit", via=False)

    def _tool_phases(self, env: RobosuiteEnv, rng: np.random.Generator) -> Iterator[list[np.ndarray]]:
        g_pos, rot = self._tool_grasp(env, rng)
        approach = rot.apply([0.0, 0.0, 1.0])
        # Up and over the wrench with the hand pointing down again (lets the arm fold back
        # into its usual posture), then tilt into the approach.
        fingers = rot.apply([1.0, 0.0, 0.0])
        neutral = Pose(np.r_[g_pos[:2] + rng.normal(0.0, 0.01, 2), 1.15 + rng.uniform(0.0, 0.04)],
                       top_down(float(np.arctan2(fingers[1], fingers[0]))))
        yield self.move(neutral, GRIPPER_OPEN, "transit", via=False)
        high = g_pos - approach * 0.10
        high[2] = 1.12 + rng.uniform(0.0, 0.04)
        yield self.move(Pose(high, rot), GRIPPER_OPEN, "transit", via=False)
        yield self.move(Pose(g_pos - approach * (0.10 + rng.uniform(-0.01, 0.03)), rot), GRIPPER_OPEN, "transit")
        g_pos, rot = self._tool_grasp(env, rng)
        approach = rot.apply([0.0, 0.0, 1.0])
        g_pos = g_pos + self.motion.contact_offset()
        yield self.move(Pose(g_pos - approach * 0.04, rot), GRIPPER_OPEN, "contact")
        yield self.move(Pose(g_pos, rot), GRIPPER_OPEN, "contact")
        yield self.grip(GRIPPER_CLOSED, steps=int(rng.integers(8, 12)))
        lift = Pose(g_pos + np.r_[rng.normal(0, 0.01, 2), 0.12 + rng.uniform(-0.01, 0.02)], rot)
        yield self.move(lift, GRIPPER_CLOSED, "transit", via=False)

        # Line the wrench's hole up with the hook's bar, just off its end, pitched top-first.
        hang, inward, bar_up = self._bar(env)
        upright = _frame_rot(-inward, -bar_up)  # wrench x (handle) hangs down; hole axis along the bar, outwards
        side = np.cross(bar_up, inward)

        def ring_rot(pitch: float) -> Rotation:  # the ring's top turned inward by ``pitch``
            return Rotation.from_rotvec(side * pitch) * upright

        def ring_at(along: float, height: float) -> np.ndarray:  # along the bar from its end, above its centre line
            return hang + inward * along + bar_up * height

        rel = self._tool_rel(env)
        pitch, r = self.ring_pitch, self.ring_inner
        far = ring_at(-self.line_up - 0.06 - rng.uniform(0.0, 0.03), self.ring_over + rng.uniform(0.01, 0.03))
        yield self.move(self._tool_goal(far, ring_rot(pitch), rel), GRIPPER_CLOSED, "transit")
        pre = ring_at(-self.line_up, self.ring_over)
        yield self.move(self._tool_goal(pre, ring_rot(pitch), rel), GRIPPER_CLOSED, "contact")
        yield from self._settle_and_correct(
            env, rng, lambda: env.site_pos("tool_hole1_center"), pre, ring_rot(pitch),
            lambda: body_pose(env, "tool_root")[1], GRIPPER_CLOSED)
        offset = self.target.pos - self._tool_goal(pre, ring_rot(pitch), rel).pos  # the corrections, kept

        def hand(along: float, height: float, p: float) -> Pose:
            goal = self._tool_goal(ring_at(along, height), ring_rot(p), rel)
            return Pose(goal.pos + offset, goal.rot)

        # The ring's top over the nub (its bottom still off the bar's end), then down until the top
        # rests just above the bar, then swung upright about that point (the bottom passes under
        # the bar's end), then slid along the bar and let go.
        top = 0.00375 + 0.001  # bar half-thickness plus a millimetre

        def resting(p: float) -> Pose:  # pitched by ``p`` with the ring's top at pivot_along, just above the bar
            return hand(self.pivot_along - r * np.sin(p), top - r * np.cos(p), p)

        yield self.move(hand(self.pivot_along - r * np.sin(pitch), self.ring_over, pitch), GRIPPER_CLOSED, "contact",
                        speed=rng.uniform(0.025, 0.035))
        for p in np.linspace(pitch, 0.0, self.pivot_steps + 1):  # lowered onto the bar, then swung upright
            yield self.move(resting(p), GRIPPER_CLOSED, "contact", speed=0.03)
        yield self.move(hand(self.pivot_along + rng.uniform(*self.thread_in), top - r - 0.0005, 0.0), GRIPPER_CLOSED,
                        "contact", speed=rng.uniform(0.03, 0.045))
        yield self.grip(GRIPPER_OPEN, steps=int(rng.integers(8, 12)))
        approach = self.target.rot.apply([0.0, 0.0, 1.0])
        back = Pose(self.target.pos - approach * rng.uniform(0.06, 0.08), self.target.rot)
        yield self.move(back, GRIPPER_OPEN, "contact", speed=0.12)
        yield self.move(Pose(back.pos + [rng.normal(0, 0.02), rng.normal(0, 0.02), 0.06], back.rot),
                        GRIPPER_OPEN, "transit", via=False)
        yield self.grip(GRIPPER_OPEN, steps=30)

    # ------------------------------------------------------------------ geometry
    @staticmethod
    def _frame_yaw(f_rot: Rotation) -> float:
        # Fingers close across the grip, along the frame's x axis, which lies flat on the table;
        # pick the sign that later leaves the wrist well inside its range (with frame_tilt: hand down and back).
        x_axis = f_rot.apply([1.0, 0.0, 0.0])
        return float(np.arctan2(x_axis[1], x_axis[0]))

    def _frame_grasp_rot(self, env: RobosuiteEnv, yaw: float) -> Rotation:
        """``top_down(yaw)`` turned by ``frame_tilt`` about ``z x d_tip`` (``d_tip``: the rod's tip
        direction on the table), so that the frame stood up puts the hand pointing down and back."""
        d_tip = env.site_pos("frame_tip_site") - env.site_pos("frame_intersection_site")
        d_tip[2] = 0.0
        axis = np.cross(UP, d_tip / np.linalg.norm(d_tip))
        return Rotation.from_rotvec(axis / np.linalg.norm(axis) * self.frame_tilt) * top_down(yaw)

    @staticmethod
    def _bar(env: RobosuiteEnv) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The hook bar's end (on its centre line), the unit vector from the end inward, and the unit
        vector up across the bar (the frame's z, orthogonal to the bar)."""
        hang, inter = env.site_pos("frame_hang_site"), env.site_pos("frame_intersection_site")
        inward = (inter - hang) / np.linalg.norm(inter - hang)
        bar_up = body_pose(env, "frame_root")[1].apply([0.0, 0.0, 1.0])
        bar_up = bar_up - np.dot(bar_up, inward) * inward
        return hang, inward, bar_up / np.linalg.norm(bar_up)

    @staticmethod
    def _hole_center(env: RobosuiteEnv) -> np.ndarray:
        """Centre of the mount's opening, at the rim."""
        sim = env.raw.sim
        walls = [np.array(sim.data.geom_xpos[sim.model.geom_name2id(f"stand_wall{i}")]) for i in range(4)]
        center = np.mean(walls, axis=0)
        center[2] = env.site_pos("stand_mount_site")[2]
        return center

    @staticmethod
    def _base_top(env: RobosuiteEnv) -> float:
        sim = env.raw.sim
        gid = sim.model.geom_name2id("stand_base")
        return float(sim.data.geom_xpos[gid][2] + sim.model.geom_size[gid][2])

    @staticmethod
    def _frame_rel(env: RobosuiteEnv) -> tuple[np.ndarray, Rotation]:
        return _in_grip(env, *body_pose(env, "frame_root"))

    @staticmethod
    def _frame_tip_local(env: RobosuiteEnv) -> np.ndarray:
        f_pos, f_rot = body_pose(env, "frame_root")
        return f_rot.inv().apply(env.site_pos("frame_tip_site") - f_pos)

    @staticmethod
    def _frame_goal(tip: np.ndarray, rot: Rotation, rel, tip_local: np.ndarray) -> Pose:
        return _grip_for(tip - rot.apply(tip_local), rot, rel)

    def _tool_grasp(self, env: RobosuiteEnv, rng: np.random.Generator) -> tuple[np.ndarray, Rotation]:
        """Grasp on the wrench's grip, fingers across the handle, approach tilted along it."""
        _, t_rot = body_pose(env, "tool_root")
        g_pos, _ = body_pose(env, "tool_grip_main")
        x, y, z = (t_rot.apply(e) for e in np.eye(3))
        tilt = self.tool_tilt + rng.normal(0.0, 0.03)
        approach = -np.cos(tilt) * z + np.sin(tilt) * x
        along = x * (self.tool_grasp_shift + rng.normal(0.0, self.noise.grasp_offset_std))
        return g_pos + along + np.array([0.0, 0.0, 0.004]), _frame_rot(approach, -y)

    @staticmethod
    def _tool_rel(env: RobosuiteEnv) -> tuple[np.ndarray, Rotation]:
        _, t_rot = body_pose(env, "tool_root")
        return _in_grip(env, env.site_pos("tool_hole1_center"), t_rot)

    @staticmethod
    def _tool_goal(ring: np.ndarray, rot: Rotation, rel) -> Pose:
        return _grip_for(ring, rot, rel)
