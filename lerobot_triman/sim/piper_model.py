"""The Piper's motion model, shared by the CAN-level simulator (`piper_can`) and the task worlds (`sim.tasks`).

Forward kinematics are piper_sdk's (`C_PiperForwardKinematics`, the Piper's DH parameters). The motors follow
their targets with a first-order lag capped at a speed, as `SimulatedPiper` documents. Joints in degrees, the
gripper and end-effector positions in millimetres, orientations in degrees.
"""

from functools import cache

import numpy as np


@cache
def _kinematics():
    from piper_sdk.kinematics.piper_fk import C_PiperForwardKinematics

    return C_PiperForwardKinematics()


def end_pose(joints_deg) -> list[float]:
    """The flange's pose in the arm's base frame: X, Y, Z (mm), RX, RY, RZ (deg), as the Piper reports it."""
    return _kinematics().CalFK(list(np.radians(np.asarray(joints_deg, dtype=np.float64)[:6])))[-1]


def slew_step(present, target, dt: float, time_constant_s: float, max_speed: float) -> np.ndarray:
    """How far the motors move in `dt` (s) toward `target`: a first-order lag of `time_constant_s`, each motor's
    step capped at `max_speed` (units per second)."""
    lag = 1 - np.exp(-dt / time_constant_s)
    cap = max_speed * dt
    return np.clip((np.asarray(target) - np.asarray(present)) * lag, -cap, cap)
