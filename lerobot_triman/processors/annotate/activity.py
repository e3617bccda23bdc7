"""When each arm moved: motion intervals from its commanded positions (no I/O).

Conventions. An arm's stream is an array (T, C) of commanded positions, one row per dataset sample at `fps`:
joints in degrees, the gripper in millimetres (the Piper's units), channel kinds given by `is_gripper`. A motion
interval `[start, end)` is in samples on the command clock, the paper's boundary rule: `start` is the last sample
at rest before the command moves, `end` one sample after the command comes to rest, so `start / fps` and
`end / fps` are the segment's times.

Detection, per arm:
1. rest wherever the command stays within `settle_*` for `min_rest_s`, or its version low-passed over `window_s`
   does (the tremor of a hand resting on a selected leader);
2. a motion between two rests counts if its low-passed speed reaches `move_*`, it lasts `min_motion_s` and it
   travels `min_travel_*`; a slow via point keeps moving, so it stays inside its motion;
3. each boundary refined to the sample: where the command leaves (reaches) its rest pose by more than `settle_*`
   or `noise_factor` times the rest's noise, moved back by a power-law fit of the departure (`onset`).
"""

from dataclasses import dataclass

import numpy as np

FIT_RANGE = 8.0  # an onset is fitted on the departure from the tolerance up to this many times it
FIT_RESIDUAL = 0.05  # the worst fit (residual SD / range of d^(1/p)) still taken as a power-law rise


@dataclass(frozen=True)
class Thresholds:
    """Motion detection settings. Speeds in deg/s (joints) and mm/s (gripper), times in s."""

    move_deg_s: float = 4.0  # a motion's (low-passed) speed must reach this somewhere
    move_mm_s: float = 4.0
    window_s: float = 0.2
    min_motion_s: float = 0.15
    min_rest_s: float = 0.2
    min_travel_deg: float = 1.0
    min_travel_mm: float = 2.0
    settle_deg: float = 0.05
    settle_mm: float = 0.1
    noise_factor: float = 4.0
    rest_window_s: float = 0.3  # how much rest on each side the rest pose and its noise are measured over
    onset_powers: tuple[float, ...] = (1.5, 2.0, 2.5, 3.0)  # how a departure from rest may grow, (t - t0)^p


@dataclass(frozen=True)
class Motion:
    """One motion interval of one arm, in samples `[start, end)`."""

    arm: str
    start: int
    end: int
    peak: float  # highest low-passed speed, in multiples of `move_*`
    noise: float  # the larger rest noise at its two ends, in multiples of the settle tolerance (1 = clean)
    gripper_events: tuple[tuple[int, str], ...] = ()  # (sample, "closes" / "opens")
    fitted: bool = False  # split or merged to match a template's count


def low_pass(x: np.ndarray, fps: int, window_s: float) -> np.ndarray:
    """`x` filtered by a triangular kernel `2 * window_s` wide (two passes of a moving average): a hand's 4-10 Hz
    tremor drops to a few percent, deliberate motion stays."""
    width = max(1, round(window_s * fps))
    kernel = np.convolve(np.ones(width), np.ones(width)) / width**2
    pad = len(kernel) // 2
    padded = np.pad(x, ((pad, len(kernel) - 1 - pad), (0, 0)), mode="edge")
    return np.stack([np.convolve(padded[:, c], kernel, mode="valid") for c in range(x.shape[1])], axis=1)


def _per_channel(is_gripper: np.ndarray, joint: float, gripper: float) -> np.ndarray:
    return np.where(is_gripper, gripper, joint)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True as [start, end) index pairs."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))


def calm_windows(x: np.ndarray, width: int, tol: np.ndarray) -> np.ndarray:
    """(T,) True inside any window of `width` samples in which no channel spans more than `tol` (C,)."""
    out = np.zeros(len(x), bool)
    if len(x) < width:
        return out
    windows = np.lib.stride_tricks.sliding_window_view(x, width, axis=0)  # (T - w + 1, C, w)
    calm = ((windows.max(axis=-1) - windows.min(axis=-1)) <= tol).all(axis=1).astype(float)
    return np.convolve(calm, np.ones(width))[: len(x)] > 0


def still(x: np.ndarray, smooth: np.ndarray, is_gripper: np.ndarray, fps: int, th: Thresholds) -> np.ndarray:
    """(T,) True where the arm rests: a window of `min_rest_s` in which the command stays within the settle
    tolerance, or its low-passed version does (a hand's tremor on an idle leader)."""
    width = max(3, round(th.min_rest_s * fps))
    tol = _per_channel(is_gripper, th.settle_deg, th.settle_mm)
    return calm_windows(x, width, tol) | calm_windows(smooth, width, tol)


def moving_runs(
    x: np.ndarray, is_gripper: np.ndarray, fps: int, th: Thresholds, allowed: np.ndarray | None = None
) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Coarse motion runs [start, end): between rests, reaching `move_*` (low-passed), lasting `min_motion_s` and
    travelling `min_travel_*`; and the low-passed speed per sample in multiples of `move_*`. `allowed` (T,) marks
    the samples at which the arm can move (in the active pair)."""
    smooth = low_pass(x, fps, th.window_s)
    speed = np.abs(np.gradient(smooth, axis=0)) * fps
    score = (speed / _per_channel(is_gripper, th.move_deg_s, th.move_mm_s)).max(axis=1)
    moving = ~still(x, smooth, is_gripper, fps, th)
    if allowed is not None:
        moving &= allowed
    travel_min = _per_channel(is_gripper, th.min_travel_deg, th.min_travel_mm)
    keep = []
    for start, end in _runs(moving):
        part = x[start:end]
        travel = part.max(axis=0) - part.min(axis=0)
        if (
            end - start >= round(th.min_motion_s * fps)
            and score[start:end].max() >= 1.0
            and (travel >= travel_min).any()
        ):
            keep.append((start, end))
    return keep, score


def fit_runs(runs: list[tuple[int, int]], score: np.ndarray, count: int, fps: int, th: Thresholds):
    """Make `count` runs, as a template says there are: merge the two runs with the shortest rest between them, or
    split a run at its calmest stretch (the lowest peak low-passed speed over `min_rest_s`), until the count fits.
    None if no run is long enough to split."""
    runs = list(runs)
    width = max(3, round(th.min_rest_s * fps))
    shortest = round(th.min_motion_s * fps)
    while len(runs) > count > 0:
        k = min(range(len(runs) - 1), key=lambda i: runs[i + 1][0] - runs[i][1])
        runs[k : k + 2] = [(runs[k][0], runs[k + 1][1])]
    while len(runs) < count:
        best = None
        for k, (start, end) in enumerate(runs):
            for t in range(start + shortest, end - shortest - width):
                calm = float(score[t : t + width].max())
                if best is None or calm < best[0]:
                    best = (calm, k, t)
        if best is None:
            return None
        _, k, t = best
        runs[k : k + 1] = [(runs[k][0], t), (t + width, runs[k][1])]
    return runs


def _rest(x: np.ndarray, tol_min: np.ndarray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose an arm rests at over `x` (median) and the tolerance around it (settle or noise x factor)."""
    pose = np.median(x, axis=0)
    sigma = 1.4826 * np.median(np.abs(x - pose), axis=0)
    return pose, np.maximum(tol_min, factor * sigma)


def onset(x: np.ndarray, pose: np.ndarray, tol: np.ndarray, powers: tuple[float, ...]) -> int | None:
    """The last sample at rest before `x` leaves `pose`, or None if it never leaves (beyond `tol`). The departure
    d(t) (the largest |x - pose| of any channel) is fitted from where it first exceeds `tol` to FIT_RANGE times
    that by c (t - t0)^p, for the p in `powers` that fits best (constant acceleration: 2, minimum jerk: 3), and t0
    is extrapolated, so a slow start is not cut short by the tolerance. A rise that no power law fits within
    FIT_RESIDUAL (noise on it) keeps the tolerance crossing itself."""
    d = np.abs(x - pose).max(axis=1)
    off = (np.abs(x - pose) > tol).any(axis=1)
    if not off.any():
        return None
    k = int(np.argmax(off))
    peak = k + int(np.argmax(d[k:]))
    beyond = np.flatnonzero(d[k : peak + 1] > FIT_RANGE * d[k])
    rise = np.arange(k, min(len(d), k + max(3, int(beyond[0]) if beyond.size else peak + 1 - k)))
    best = None
    for p in powers:
        y = d[rise] ** (1 / p)
        if len(rise) < 3 or np.ptp(y) == 0:
            continue
        slope, intercept = np.polyfit(rise, y, 1)
        residual = float(np.std(y - (slope * rise + intercept)) / np.ptp(y))
        if slope > 0 and (best is None or residual < best[0]):
            best = (residual, -intercept / slope)
    if best is None or best[0] > FIT_RESIDUAL:
        return k - 1
    return int(min(max(round(best[1]), 0), k - 1))


def refine(
    x: np.ndarray, run: tuple[int, int], rests: tuple[int, int], is_gripper: np.ndarray, fps: int, th: Thresholds
) -> tuple[int, int, float]:
    """Sample-exact [start, end) of a coarse run and its noise level. `rests` are the ends of the neighbouring
    coarse runs: the rest before is measured in [rests[0], start], the rest after in [end, rests[1]), each over
    at most `rest_window_s`, and the boundaries are searched between them."""
    start, end = run
    lo, hi = rests
    tol_min = _per_channel(is_gripper, th.settle_deg, th.settle_mm)
    span = max(2, round(th.rest_window_s * fps))
    first_rest, last_rest = max(lo, start - span), min(hi, end + span)
    pose0, tol0 = _rest(x[first_rest : start + 1], tol_min, th.noise_factor)
    pose1, tol1 = _rest(x[max(end - 1, lo) : last_rest], tol_min, th.noise_factor)
    k = onset(x[first_rest:end], pose0, tol0, th.onset_powers)
    first = start if k is None else first_rest + k
    k = onset(x[start:last_rest][::-1], pose1, tol1, th.onset_powers)
    last = end if k is None else last_rest - 1 - k + 1
    first = min(max(first, lo), end - 1)
    last = max(min(last, hi), first + 1)
    noise = float(max((tol0 / tol_min).max(), (tol1 / tol_min).max()))
    return first, last, noise


def gripper_events(g: np.ndarray, start: int, end: int, fps: int, th: Thresholds) -> tuple[tuple[int, str], ...]:
    """Where the gripper starts closing or opening inside [start, end) (by more than `min_travel_mm`)."""
    speed = np.diff(g[start:end]) * fps
    events, direction = [], 0
    for run_start, run_end in _runs(np.abs(speed) > th.move_mm_s):
        change = g[start + run_end] - g[start + run_start]
        if abs(change) < th.min_travel_mm:
            continue
        sign = int(np.sign(change))
        if sign != direction:
            events.append((start + run_start, "closes" if sign < 0 else "opens"))
            direction = sign
    return tuple(events)


def arm_motions(
    arm: str,
    x: np.ndarray,
    is_gripper: np.ndarray,
    fps: int,
    th: Thresholds = Thresholds(),
    allowed: np.ndarray | None = None,
    count: int | None = None,
) -> list[Motion] | None:
    """Every motion interval of one arm, in time order, refined to the sample and never overlapping. With
    `count` (a template's), exactly that many (see `fit_runs`), or None where that is impossible."""
    runs, score = moving_runs(x, is_gripper, fps, th, allowed)
    fitted = count is not None and len(runs) != count
    if fitted:
        runs = fit_runs(runs, score, count, fps, th)
        if runs is None:
            return None
    motions: list[Motion] = []
    grip = np.flatnonzero(is_gripper)
    for i, (start, end) in enumerate(runs):
        lo = max(runs[i - 1][1], motions[-1].end) if motions else 0
        hi = runs[i + 1][0] if i + 1 < len(runs) else len(x)
        first, last, noise = refine(x, (start, end), (lo, hi), is_gripper, fps, th)
        events = gripper_events(x[:, grip[0]], first, last, fps, th) if grip.size else ()
        motions.append(Motion(arm, first, last, float(score[start:end].max()), noise, events, fitted))
    return motions
