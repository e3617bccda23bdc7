"""Reading the simulator's own trace (`--robot.sim_trace`): how fast each arm really moved, and when it engaged."""

from pathlib import Path

import numpy as np

from lerobot_triman.robots.piper_arm.approach import MAX_STEP_S

GRIPPER_WINDOW_S = 0.25


def load(path: Path) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Per arm: rows of (wall time s, J1..J6 deg, gripper mm, enabled); and per arm the time it engaged."""
    data = np.load(path)
    arms = {key.removeprefix("arm_"): data[key] for key in data.files if key.startswith("arm_")}
    engaged = {}
    for stamp, arm, event in data["events"]:
        if event == "engaged":
            engaged.setdefault(arm, float(stamp))
    return arms, engaged


def peak_speeds(rows: np.ndarray, until_s: float) -> tuple[float, float]:
    """Before `until_s`: the fastest joint speed between two simulator steps (deg/s), and the fastest gripper
    speed over any 0.25 s window (mm/s; the gripper has no speed setting of its own, and its command ramps)."""
    rows = rows[rows[:, 0] < until_s]
    t = rows[:, 0]
    joints = np.abs(np.diff(rows[:, 1:7], axis=0)) / np.diff(t)[:, None]
    later = np.searchsorted(t, t + GRIPPER_WINDOW_S)
    ok = later < len(t)
    gripper = np.abs(rows[later[ok], 7] - rows[ok, 7]) / (t[later[ok]] - t[ok])
    return float(joints.max(initial=0.0)), float(gripper.max(initial=0.0))


def assert_first_motion_was_slow(path: Path, *, deg_s=20.0, mm_s=20.0, require_engaged=True) -> dict:
    """Every arm engaged, and before it did no joint move faster than `deg_s` (the arm's own speed setting holds
    them to it) nor the gripper faster than its command ramp allows: `mm_s` per second of wall-clock time, each
    command counting the time since the one before (at most MAX_STEP_S), so that a window may hold one step more.
    Returns per arm how far it travelled before engaging (deg, largest joint)."""
    trace, engaged = load(path)
    travelled = {}
    for arm in ("left", "right", "aux"):
        assert arm in engaged or not require_engaged, f"arm {arm} never engaged"
        until = engaged.get(arm, np.inf)
        joint, gripper = peak_speeds(trace[arm], until)
        assert joint <= deg_s, f"arm {arm}: a joint moved at {joint:.1f} deg/s before engaging"
        bound = mm_s * (1 + MAX_STEP_S / GRIPPER_WINDOW_S)
        assert gripper <= bound, f"arm {arm}: the gripper moved at {gripper:.1f} mm/s before engaging"
        before = trace[arm][trace[arm][:, 0] < until]
        travelled[arm] = float(np.abs(before[-1, 1:7] - before[0, 1:7]).max())
    return travelled
