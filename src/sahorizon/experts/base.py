"""Waypoint experts with phase-dependent variability, shaped like proficient-human (PH) data.

Spatial Attention is a property of the demonstrator's action distribution, so the experts vary
the way people do: loose in free-space *transit* (random via-points, speed, timing, small
pauses) and tight near *contact* (pre-grasp, grasp, place, insert), where deviations are small.
All noise scales live in :class:`ExpertNoise`; the README documents them as a modelling choice.

An expert is a generator of absolute 7-D actions. Each phase is planned from the true simulator
state when the phase starts (closed loop between phases, open loop within one), so an expert
adapts to where the object actually ended up after the previous phase.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from sahorizon.envs.robosuite_env import Obs, RobosuiteEnv

Kind = Literal["transit", "contact"]
GRIPPER_OPEN, GRIPPER_CLOSED = -1.0, 1.0


@dataclass(frozen=True)
class ExpertNoise:
    """Per-phase noise scales (metres, m/s, radians, steps at 20 Hz)."""

    # transit: free-space moves
    transit_speed: tuple[float, float] = (0.25, 0.45)  # m/s, drawn per segment
    transit_via_std: float = 0.04  # lateral/vertical offset of a via-point at mid-segment
    transit_pause_prob: float = 0.25  # chance of a short pause before a transit segment
    transit_pause_steps: tuple[int, int] = (2, 8)
    transit_jitter_std: float = 0.002  # per-step position jitter of the target
    # contact: pre-grasp, grasp, place, insert
    contact_speed: tuple[float, float] = (0.08, 0.12)
    contact_pos_std: float = 0.002  # offset of a contact target
    contact_jitter_std: float = 0.0003
    contact_settle_steps: tuple[int, int] = (3, 6)  # hold at the end of a contact segment
    # grasp randomisation, bounded to what still succeeds (per-task experts may narrow it)
    grasp_yaw_std: float = 0.08  # rad
    grasp_offset_std: float = 0.004  # m, in the object's horizontal plane

    def __post_init__(self) -> None:
        for name in ("transit_speed", "contact_speed", "transit_pause_steps", "contact_settle_steps"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} must be an ordered non-negative range, got {(lo, hi)}")
        if not 0.0 <= self.transit_pause_prob <= 1.0:
            raise ValueError(f"transit_pause_prob must be in [0, 1], got {self.transit_pause_prob}")
        for name in ("transit_via_std", "transit_jitter_std", "contact_pos_std", "contact_jitter_std",
                     "grasp_yaw_std", "grasp_offset_std"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")


@dataclass(frozen=True)
class Pose:
    pos: np.ndarray  # (3,) world position of the gripper site
    rot: Rotation  # world orientation of the gripper site

    def action(self, gripper: float) -> np.ndarray:
        """Absolute OSC action ``(7,)``: position, axis-angle, gripper."""
        return np.concatenate([self.pos, self.rot.as_rotvec(), [gripper]])


def top_down(yaw: float) -> Rotation:
    """Gripper pointing straight down (site z-axis = -world z), rotated by ``yaw`` about world z."""
    c, s = np.cos(yaw), np.sin(yaw)
    x_axis, y_axis, z_axis = np.array([c, s, 0.0]), np.array([s, -c, 0.0]), np.array([0.0, 0.0, -1.0])
    return Rotation.from_matrix(np.stack([x_axis, y_axis, z_axis], axis=1))


def wrap_yaw(yaw: float, reference: float, period: float) -> float:
    """The yaw equivalent to ``yaw`` (mod ``period``) closest to ``reference``."""
    return reference + (yaw - reference + period / 2) % period - period / 2


def gripper_yaw(rot: Rotation) -> float:
    x_axis = rot.as_matrix()[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


def site_pose(obs: Obs) -> Pose:
    return Pose(np.asarray(obs["robot0_eef_pos"], dtype=float),
                Rotation.from_quat(obs["robot0_eef_quat_site"]))


def body_pose(env: RobosuiteEnv, body: str) -> tuple[np.ndarray, Rotation]:
    """True world pose of a MuJoCo body (experts may read the simulator; policies may not)."""
    sim = env.raw.sim
    bid = sim.model.body_name2id(body)
    quat_wxyz = np.array(sim.data.body_xquat[bid])
    return np.array(sim.data.body_xpos[bid]), Rotation.from_quat(np.roll(quat_wxyz, -1))


def gripper_site_pose(env: RobosuiteEnv) -> Pose:
    """The gripper site's true pose now (where the arm is, not where it was told to be)."""
    pos, rot = env.eef_site_pose()
    return Pose(pos, Rotation.from_matrix(rot))


def object_in_hand(env: RobosuiteEnv, body: str) -> Pose:
    """Pose of ``body`` in the gripper-site frame, measured after a grasp has settled."""
    hand = gripper_site_pose(env)
    pos, rot = body_pose(env, body)
    return Pose(hand.rot.inv().apply(pos - hand.pos), hand.rot.inv() * rot)


def hand_for_object(obj_in_hand: Pose, obj_goal: Pose) -> Pose:
    """Gripper pose that puts a held object at ``obj_goal``: T_hand = T_goal · T_obj_in_hand⁻¹."""
    rot = obj_goal.rot * obj_in_hand.rot.inv()
    return Pose(obj_goal.pos - rot.apply(obj_in_hand.pos), rot)


@dataclass(frozen=True)
class TraceStep:
    """What the expert's mean action at one step depends on (for the ground-truth SA).

    ``weight``: ∂(commanded position) / ∂(observed object position), a multiple of the identity:
    ``(1 − s)·w_start + s·w_goal`` along a segment whose end poses follow the object with weights
    ``w`` (1 for poses planned from the object's position before it is grasped, 0 otherwise).
    ``pos_std`` ``(3,)``: std of the commanded position around that mean, given the observation
    and the phase: the goal's and start's random offsets, the via-point and the jitter.
    """

    kind: str  # "transit", "contact", "hold", "pause"
    s: float  # progress along the segment, 1 while holding
    weight: float
    pos_std: tuple[float, float, float]


@dataclass
class Motion:
    """Moves the gripper site from its current target to ``goal`` with a phase's variability."""

    rng: np.random.Generator
    noise: ExpertNoise = field(default_factory=ExpertNoise)

    def segment(self, start: Pose, goal: Pose, gripper: float, kind: Kind,
                speed: float | None = None, via: bool = True) -> list[np.ndarray]:
        """Actions ``[(7,)] * n`` along a min-jerk profile from ``start`` to ``goal``."""
        n = self.noise
        if kind == "transit":
            speed = speed or self.rng.uniform(*n.transit_speed)
            jitter = n.transit_jitter_std
        else:
            speed = speed or self.rng.uniform(*n.contact_speed)
            jitter = n.contact_jitter_std
        dist = float(np.linalg.norm(goal.pos - start.pos))
        ang = float((goal.rot * start.rot.inv()).magnitude())
        steps = max(2, int(np.ceil(max(dist / speed, ang / 1.5) * 20)))
        s = np.linspace(0.0, 1.0, steps + 1)[1:]
        s = 10 * s**3 - 15 * s**4 + 6 * s**5  # min-jerk: people accelerate smoothly
        path = start.pos[None] + s[:, None] * (goal.pos - start.pos)[None]
        bent = kind == "transit" and via and dist > 0.03
        if bent:
            # Bend through a random via-point (a bump peaking mid-segment, zero at both ends).
            offset = self.rng.normal(0.0, n.transit_via_std, 3)
            offset[2] = abs(offset[2])  # bend over obstacles, never dip into them
            path = path + np.sin(np.pi * s)[:, None] * offset[None]
        path = path + self.rng.normal(0.0, jitter, path.shape) * np.sin(np.pi * s)[:, None]
        rots = Slerp([0.0, 1.0], Rotation.concatenate([start.rot, goal.rot]))(s)
        actions = [np.concatenate([p, r.as_rotvec(), [gripper]]) for p, r in zip(path, rots)]
        settle = 0
        if kind == "contact":
            settle = int(self.rng.integers(n.contact_settle_steps[0], n.contact_settle_steps[1] + 1))
            actions += [goal.action(gripper)] * settle
        # for the expert's trace (no extra draws): progress per action, and the spread that the
        # via-point and the jitter add around the straight min-jerk path
        bump = np.sin(np.pi * s)
        spread = np.sqrt((n.transit_via_std**2 if bent else 0.0) + jitter**2) * bump
        self.last_profile = (np.r_[s, np.ones(settle)], np.r_[spread, np.zeros(settle)])
        return actions

    def pause(self, pose: Pose, gripper: float) -> list[np.ndarray]:
        """A short hesitation before a transit move, with probability ``transit_pause_prob``."""
        n = self.noise
        if self.rng.random() >= n.transit_pause_prob:
            return []
        return [pose.action(gripper)] * int(self.rng.integers(n.transit_pause_steps[0],
                                                             n.transit_pause_steps[1] + 1))

    def hold(self, pose: Pose, gripper: float, steps: int) -> list[np.ndarray]:
        return [pose.action(gripper)] * steps

    def contact_offset(self) -> np.ndarray:
        return self.rng.normal(0.0, self.noise.contact_pos_std, 3)


class Expert:
    """Base class: ``actions(env, obs, rng)`` yields absolute actions until the task is done.

    Subclasses write :meth:`phases`, a generator that, at each phase boundary, reads the true
    state and yields lists of actions. :attr:`target` tracks the last commanded pose so that
    segments chain from where the arm was told to be, not from where it lagged to; phases are
    planned eagerly, so :meth:`move` advances it as soon as a segment is built.
    """

    task: str = ""
    approach_height: float = 0.08  # m above the grasp point where the approach ends (approach_and_grasp)

    def __init__(self, noise: ExpertNoise | None = None):
        self.noise = noise or ExpertNoise()

    def actions(self, env: RobosuiteEnv, obs: Obs, rng: np.random.Generator) -> Iterator[np.ndarray]:
        self.motion = Motion(rng, self.noise)
        self.target = site_pose(obs)
        self.trace: list[TraceStep] = []
        self._target_weight, self._target_noise = 0.0, {}
        self.grasped = False
        for chunk in self.phases(env, rng):
            yield from chunk

    def move(self, goal: Pose, gripper: float, kind: Kind, follows_object: bool = False,
             goal_noise: dict[str, np.ndarray] | None = None, **kw) -> list[np.ndarray]:
        """Pause-or-not then a segment from the current target to ``goal``.

        ``follows_object``: ``goal`` was computed from the object's observed position (before a
        grasp); ``goal_noise``: the independent random offsets in ``goal``, by name, with their
        std ``(3,)``. A draw shared by two poses (the grasp offset is in both the approach and the
        grasp pose) keeps its name, so its spread along the segment is not double counted. Both
        only feed :attr:`trace`; the actions do not depend on them.
        """
        out = self.motion.pause(self.target, gripper) if kind == "transit" else []
        self._trace_hold(len(out), "pause")
        out += self.motion.segment(self.target, goal, gripper, kind, **kw)
        w_goal = 1.0 if follows_object and not self.grasped else 0.0
        w_start = self._target_weight if not self.grasped else 0.0
        noise_goal = {k: np.asarray(v, dtype=float) for k, v in (goal_noise or {}).items()}
        noise_start = self._target_noise
        for s, spread in zip(*self.motion.last_profile):
            var = spread**2 * np.ones(3)
            for name in set(noise_start) | set(noise_goal):
                std = noise_start.get(name, noise_goal.get(name))
                coef = (1 - s) * (name in noise_start) + s * (name in noise_goal)
                var = var + (coef * std) ** 2
            self.trace.append(TraceStep(kind, float(s), (1 - s) * w_start + s * w_goal, tuple(np.sqrt(var))))
        self.target = goal
        self._target_weight, self._target_noise = w_goal, noise_goal
        return out

    def approach_and_grasp(self, grasp: np.ndarray, rot: Rotation, rng: np.random.Generator
                           ) -> Iterator[list[np.ndarray]]:
        """Transit to above ``grasp``, descend slowly onto it and close the gripper (Lift, Can).

        ``grasp`` holds the object's observed position plus the grasp and contact offsets, whose
        spreads (and the approach height's, uniform over 5 cm) go to :attr:`trace`.
        """
        n = self.noise
        grasp_noise = {"grasp_offset": np.r_[n.grasp_offset_std, n.grasp_offset_std, 0.0],
                       "contact_offset": np.full(3, n.contact_pos_std)}
        approach_noise = grasp_noise | {"approach_height": np.r_[0.0, 0.0, 0.05 / np.sqrt(12)]}
        yield self.move(Pose(grasp + [0, 0, self.approach_height + rng.uniform(-0.02, 0.03)], rot),
                        GRIPPER_OPEN, "transit", follows_object=True, goal_noise=approach_noise)
        yield self.move(Pose(grasp, rot), GRIPPER_OPEN, "contact", follows_object=True, goal_noise=grasp_noise)
        yield self.grip(GRIPPER_CLOSED, steps=int(rng.integers(8, 12)))

    def grip(self, gripper: float, steps: int = 10) -> list[np.ndarray]:
        out = self.motion.hold(self.target, gripper, steps)
        self._trace_hold(steps, "hold")
        if gripper == GRIPPER_CLOSED:
            self.grasped = True  # the object now moves with the hand: later plans ignore its pose
        return out

    def _trace_hold(self, steps: int, kind: str) -> None:
        weight = self._target_weight if not self.grasped else 0.0
        var = sum((v**2 for v in self._target_noise.values()), np.zeros(3))
        self.trace += [TraceStep(kind, 1.0, weight, tuple(np.sqrt(var)))] * steps

    def phases(self, env: RobosuiteEnv, rng: np.random.Generator) -> Iterator[list[np.ndarray]]:
        raise NotImplementedError
