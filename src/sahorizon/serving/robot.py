"""Driving a robot through a policy server: the :class:`Robot` protocol and a fixed-rate control loop.

A robot needs two things: the latest observation and a way to command one action. The loop
(:func:`drive`) runs the ordinary executor (``ChunkExecutor(RemotePolicy(client), ServerHorizon())``)
at ``hz`` (20 Hz, the demonstrations' rate): each tick it reads ``o_t``, asks the executor for
``a_t`` and sends it, then sleeps to the next tick.

When a reply arrives late. The executor asks the server only when its queue is empty, and waits
for the reply; meanwhile no action is sent, so the robot holds its last commanded target (an
absolute OSC pose action means "go to / stay at this pose"). The tick that waited is counted in
``DriveLog.late_ticks`` with its overrun; the schedule then restarts from that tick, so the
loop never sends actions in a burst to catch up. Every queued action is sent exactly once, in
order: none is repeated or skipped, late or not (tested against the in-process episode).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

CONTROL_HZ = 20.0


class Robot(Protocol):
    """What the control loop needs of a robot (real or simulated)."""

    def observe(self) -> dict[str, np.ndarray]:
        """The latest observation ``{key: (D,)}`` with at least the served policy's keys."""
        ...

    def act(self, action: np.ndarray) -> None:
        """Command one environment action ``(7,)``: ``[pos(3), axis_angle(3), gripper(1)]``, absolute."""
        ...


@dataclass
class DriveLog:
    steps: int = 0
    late_ticks: int = 0  # ticks whose action was sent after the tick's deadline
    worst_overrun_ms: float = 0.0
    actions: list[np.ndarray] = field(default_factory=list)  # every action sent, (7,) each


def drive(robot: Robot, act: Callable[[dict[str, np.ndarray]], np.ndarray], steps: int, hz: float | None = CONTROL_HZ,
          stop: Callable[[], bool] | None = None, clock: Callable[[], float] = time.monotonic,
          sleep: Callable[[float], None] = time.sleep) -> DriveLog:
    """Run ``steps`` ticks (fewer if ``stop()`` says so after a tick) of observe -> ``act`` (e.g. an
    executor's ``act``) -> ``robot.act``; ``hz`` None runs as fast as replies come (simulation)."""
    log = DriveLog()
    period = None if hz is None else 1.0 / hz
    deadline = clock() + (period or 0.0)
    for _ in range(steps):
        action = np.asarray(act(robot.observe()), dtype=np.float64)
        robot.act(action)
        log.steps += 1
        log.actions.append(action)
        if stop is not None and stop():
            break
        if period is None:
            continue
        now = clock()
        if now > deadline:
            log.late_ticks += 1
            log.worst_overrun_ms = max(log.worst_overrun_ms, (now - deadline) * 1e3)
            deadline = now + period  # restart the schedule: no burst of catch-up actions
        else:
            sleep(deadline - now)
            deadline += period
    return log


class SimRobot:
    """A simulated robot: an :class:`~sahorizon.envs.protocol.Env` episode behind the Robot protocol
    (``observe`` gives the last observation, ``act`` steps the simulator)."""

    def __init__(self, env, seed: int):
        self.env, self.obs = env, env.reset(seed)
        self.done = self.success = False

    def observe(self) -> dict[str, np.ndarray]:
        return self.obs

    def act(self, action: np.ndarray) -> None:
        result = self.env.step(action)
        self.obs, self.done, self.success = result.obs, result.done or result.success, result.success
