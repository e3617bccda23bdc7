"""The ranges one arm may be commanded in, and its rest pose, as plain logic. Degrees and millimetres.

Three layers, each only narrowing: the Piper's documented ranges (`piper_spec.LIMITS`), the configured
`limits`, and the limits the arm itself reports in its 0x473 replies (motor, max / min angle in 0.1 deg), which
it enforces: a target beyond them is not followed (arm status 0x04, piper_sdk issue 94). A reported range wider
than the others is ignored, a narrower one kept; one with its minimum above its maximum, or that leaves no range,
is taken as corrupted (pyAgxArm issue 55 reports corrupted firmware limits) and refused.

A rest pose is where `disconnect_mode=rest` disables the motors, and disabling "will cut power to all motors
immediately" (AgileX `Q&A.MD`): it must rest J2 on its lower and J3 on its upper mechanical stop, and lie inside
the limits, or the arm would be disabled off its stops and fall.
"""

from lerobot_triman.piper_spec import FEATURES, JOINTS, LIMITS, REST_POSE

Limits = dict[str, tuple[float, float]]
STOPS = {"joint_2.pos": LIMITS["joint_2.pos"][0], "joint_3.pos": LIMITS["joint_3.pos"][1]}  # the folded arm's stops
STOP_TOLERANCE_DEG = 1.0  # J2 / J3 this close to their stops rest on them


def configured_limits(own: dict[str, list[float]]) -> tuple[Limits, list[str]]:
    """The Piper's limits tightened by configured ones, and the problems of the configuration (unknown features,
    ranges that leave nothing inside the Piper's)."""
    limits, problems = dict(LIMITS), []
    for key, bounds in own.items():
        if key not in limits:
            problems.append(f"limits: unknown feature '{key}' (one of {list(FEATURES)})")
            continue
        if len(bounds) != 2:
            problems.append(f"limits: {key} needs [min, max], got {list(bounds)}")
            continue
        low, high = max(float(bounds[0]), limits[key][0]), min(float(bounds[1]), limits[key][1])
        if low > high:
            problems.append(f"limits: {key} {list(bounds)} leaves no range inside the Piper's {list(LIMITS[key])}")
            continue
        limits[key] = (low, high)
    return limits, problems


def rest_pose_problems(rest_pose: dict[str, float], limits: Limits) -> list[str]:
    """Why disabling the arm at `rest_pose` could drop it, or why the pose cannot be reached, each with its fix."""
    problems = [f"rest_pose: unknown feature '{k}' (one of {list(FEATURES)})" for k in rest_pose if k not in LIMITS]
    for key, stop in STOPS.items():
        if key in rest_pose and abs(rest_pose[key] - stop) > STOP_TOLERANCE_DEG:
            problems.append(
                f"rest_pose: {key} = {rest_pose[key]:g} is off its mechanical stop ({stop:g}), and a Piper disabled "
                f"off its stops falls. Fix: leave {key} out (it defaults to {stop:g}) or set it to {stop:g}; the "
                "other joints may rest anywhere inside the limits"
            )
    for key, value in rest_pose.items():
        low, high = limits.get(key, (value, value))
        if not low <= value <= high:
            problems.append(
                f"rest_pose: {key} = {value:g} lies outside the limits [{low:g}, {high:g}], so the arm could not get "
                f"there. Fix: widen limits.{key} to include it, or choose a rest pose inside them"
            )
    return problems


def rest_pose(own: dict[str, float]) -> dict[str, float]:
    """The configured rest pose merged over the default one (folded on the stops, everything else at 0)."""
    return {**REST_POSE, **own}


def reported_limits(
    limits: Limits, raw: dict[int, tuple[int, int]], interface: str
) -> tuple[Limits, list[str], list[str]]:
    """`limits` narrowed by the arm's own 0x473 replies (motor 1..6 -> (min, max) in 0.1 deg): the limits, the
    problems (corrupted replies, each with its fix for the arm on `interface`) and notes (the joints a reply
    narrowed)."""
    limits, problems, notes = dict(limits), [], []
    for motor, (low_raw, high_raw) in sorted(raw.items()):
        if not 1 <= motor <= 6:
            continue
        key, low, high = JOINTS[motor - 1], low_raw / 10, high_raw / 10
        narrowed = (max(limits[key][0], low), min(limits[key][1], high))
        if low > high or narrowed[0] > narrowed[1]:
            problems.append(
                f"it reports {key} limits [{low:g}, {high:g}] deg (0x473), which leave no range inside "
                f"[{limits[key][0]:g}, {limits[key][1]:g}]: corrupted firmware limits. Fix: restore its default "
                f"limits, {restore_limits(interface)}"
            )
        elif narrowed != limits[key]:
            notes.append(f"{key} [{narrowed[0]:g}, {narrowed[1]:g}]")
            limits[key] = narrowed
    return limits, problems, notes


def restore_limits(interface: str) -> str:
    """How to put every joint limit of the arm on `interface` back to AgileX's defaults."""
    return (
        f"with piper_sdk: C_PiperInterface_V2('{interface}').ArmParamEnquiryAndConfig(0x00, 0x02, 0x00, 0x00, 0x03) "
        "(every joint limit, top speed and acceleration back to the defaults), then, supporting the arm, "
        "power-cycle it"
    )


def off_stops(present: dict[str, float]) -> list[str]:
    """J2 / J3 readings off their mechanical stops, e.g. `joint_2.pos = 12.0 (stop 0)`; empty when resting."""
    return [
        f"{key} = {present[key]:.1f} (stop {stop:g})"
        for key, stop in STOPS.items()
        if abs(present[key] - stop) > STOP_TOLERANCE_DEG
    ]


def clamp(pose: dict[str, float], limits: Limits) -> dict[str, float]:
    return {k: min(max(v, limits[k][0]), limits[k][1]) for k, v in pose.items()}
