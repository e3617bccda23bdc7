"""When each arm moved: motion intervals from its commanded positions (no I/O).

Conventions. An arm's stream is an array (T, C) of commanded positions, one row per sample at `fps` on a uniform
clock: joints in degrees, the gripper in millimetres (the Piper's units), channel kinds given by `is_gripper`. A
motion interval `[start, end)` is in samples on the command clock, the paper's boundary rule: `start` is the last
sample at rest before the command moves, `end` one sample after the command comes to rest, so `start / fps` and
`end / fps` are the segment's times.

Detection, per arm, every tolerance set from the arm's own signal:
1. noise: a 3-sample median removes one-sample spikes and repeated readings; each channel's noise floor is the
   robust SD of its second difference (encoder noise, and the tremor of a hand on the leader), over the episode
   and, at each boundary, over the rest beside it;
2. rest and motion: a sample rests where every channel's speed (the command low-passed over `window_s`) is under
   `rest_*` and `noise_factor` speed-noise SDs (a hand sagging at a fraction of a degree per second rests), or
   inside a stretch of `min_rest_s` that stays within `settle_*` and `noise_factor` noise SDs (raw, or with the
   tremor filtered out). A motion is a run between rests of at least `min_rest_s` that reaches `move_*`, lasts
   `min_motion_s` and travels `min_travel_*` (and `noise_factor` noise SDs);
3. blends: a motion whose speed dips below `blend_dip` of the peaks on either side while its direction turns by
   more than `blend_turn_deg` (but less than 180 - `blend_turn_deg`: going straight back is out and back, one
   motion) and whose two parts travel comparably (the smaller at least a quarter of the larger) is two motions
   with no rest between, split at the speed minimum and flagged;
4. boundaries: each onset is a change point, fitted to the channels that carry the motion over the rest before
   it (at most `fit_before_s`, half of a short rest) and its first departure (up to `fit_sigmas` noise SDs or
   `fit_rise` of the whole): a drifting rest (a line) plus c (t - t0)^p from t0 on, both low-passed over
   `tremor_s` as the data are, for the p in `onset_powers` and the t0 (from `fit_lead_s` before the speed's
   crossing to `fit_lag_s` after it) with the least squared error, so neither noise, tremor, drift nor a slow
   start moves it. The same backwards in time for each end. `uncertainty_s` is the half-width of the t0 whose
   fit is not significantly worse (likelihood ratio under LIKELIHOOD_SPAN);
5. the core: where the motion's path (its low-passed speed integrated) covers CORE and 1 - CORE of its length,
   which `grouping.py` compares between arms.
"""

import itertools
from dataclasses import dataclass

import numpy as np

SIGMA_FLOOR = 1e-3  # noise floor (deg, mm) assumed for a noise-free stream: a leader's encoder resolution
LIKELIHOOD_SPAN = 4.0  # n log(SSE / SSE_min) within which an onset time is as plausible as the best one
FIT_STEP = 0.25  # samples between the onset times tried
CORE = 0.1  # a motion's core is the middle 1 - 2 CORE of its path


@dataclass(frozen=True)
class Thresholds:
    """Motion detection settings. Speeds in deg/s (joints) and mm/s (gripper), times in s. The rest, fit, blend
    and coupling values are tuned by `benchmarks/annotate_accuracy.py --tune` on its tuning split."""

    move_deg_s: float = 4.0  # a motion's (low-passed) speed must reach this somewhere
    move_mm_s: float = 4.0
    rest_deg_s: float = 0.6  # slower than this, and than noise_factor speed-noise SDs, is rest
    rest_mm_s: float = 1.0
    settle_deg: float = 0.05  # or, for `min_rest_s`, staying within this and `noise_factor` noise SDs, is rest
    settle_mm: float = 0.1
    window_s: float = 0.2
    tremor_s: float = 0.12  # the boundary fit's low-pass, which nulls a hand's 7-11 Hz tremor
    min_motion_s: float = 0.15
    min_rest_s: float = 0.15
    min_travel_deg: float = 1.0
    min_travel_mm: float = 2.0
    noise_factor: float = 4.0
    blend_dip: float = 0.5  # a blend's speed minimum, as a share of the lower peak beside it
    blend_turn_deg: float = 45.0  # how far a blend's direction turns
    fit_before_s: float = 0.5  # rest before an onset (after an end) the change-point fit uses
    fit_lead_s: float = 0.2  # how far before the speed's crossing an onset may be
    fit_lag_s: float = 0.0  # and after it (the low-passed speed crosses early, not late)
    fit_sigmas: float = 15.0  # and the motion until it departs from rest by this many noise SDs
    fit_rise: float = 0.03  # (or this share of its largest departure, if less)
    onset_powers: tuple[float, ...] = (1.5, 2.0, 2.5, 3.0)  # how a departure from rest may grow, (t - t0)^p


@dataclass(frozen=True)
class Motion:
    """One motion interval of one arm, in samples `[start, end)`."""

    arm: str
    start: int
    end: int
    peak: float  # highest low-passed speed, in multiples of `move_*`
    noise: float  # the arm's noise floor, deg (the largest joint's)
    gripper_events: tuple[tuple[int, str], ...] = ()  # (sample, "closes" / "opens")
    fitted: bool = False  # split or merged to match a template's count
    blended: bool = False  # one of its ends is a blend's speed minimum, not a rest
    uncertainty_s: float = 0.0  # the larger boundary's uncertainty
    core: tuple[float, float] = (0.0, 0.0)  # samples at which its path covers CORE and 1 - CORE of its length


def low_pass(x: np.ndarray, fps: int, window_s: float) -> np.ndarray:
    """`x` filtered by a triangular kernel `2 * window_s` wide (two passes of a moving average): a hand's 4-10 Hz
    tremor drops to a few percent, deliberate motion stays."""
    return _filter(x, _triangle(_width(window_s, fps)))


def _width(window_s: float, fps: int) -> int:
    return max(1, round(window_s * fps))


def _triangle(width: int) -> np.ndarray:
    return np.convolve(np.ones(width), np.ones(width)) / width**2


def _filter(x: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    pad = len(kernel) // 2
    padded = np.pad(x, ((pad, len(kernel) - 1 - pad), (0, 0)), mode="edge")
    return np.stack([np.convolve(padded[:, c], kernel, mode="valid") for c in range(x.shape[1])], axis=1)


def despike(x: np.ndarray) -> np.ndarray:
    """A 3-sample running median (the ends kept): a one-sample spike or a repeated reading leaves no step."""
    if len(x) < 3:
        return x.copy()
    out = x.copy()
    out[1:-1] = np.median(np.stack([x[:-2], x[1:-1], x[2:]]), axis=0)
    return out


def noise_floor(x: np.ndarray) -> np.ndarray:
    """(C,) per channel, the SD of white noise that would give `x`'s second differences (median absolute value):
    motion's own curvature at 50 Hz is small next to it, and most samples are at rest."""
    if len(x) < 3:
        return np.full(x.shape[1], SIGMA_FLOOR)
    d2 = x[2:] - 2 * x[1:-1] + x[:-2]
    return np.maximum(SIGMA_FLOOR, 1.4826 * np.median(np.abs(d2), axis=0) / np.sqrt(6))


def speed_noise(fps: int, window_s: float) -> float:
    """The speed SD (per unit of white position noise SD) that `speeds` gives: the filter's norm times fps."""
    kernel = np.gradient(_triangle(_width(window_s, fps)))
    return float(np.linalg.norm(kernel) * fps)


def _per_channel(is_gripper: np.ndarray, joint: float, gripper: float) -> np.ndarray:
    return np.where(is_gripper, gripper, joint)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True as [start, end) index pairs."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))


@dataclass(frozen=True)
class Signal:
    """An arm's stream prepared for detection: despiked, its noise floor (C,), low-passed speed (T, C) and the
    per-sample score (speed in multiples of the motion threshold, the highest channel)."""

    x: np.ndarray
    smooth: np.ndarray  # x low-passed over `tremor_s` (a hand's tremor removed)
    sigma: np.ndarray
    speed: np.ndarray
    score: np.ndarray
    rest_speed: np.ndarray  # (C,) the speed under which a channel rests


def prepare(x: np.ndarray, is_gripper: np.ndarray, fps: int, th: Thresholds) -> Signal:
    clean = despike(x)
    sigma = noise_floor(clean)
    speed = np.gradient(low_pass(clean, fps, th.window_s), axis=0) * fps
    noise = th.noise_factor * sigma * speed_noise(fps, th.window_s)
    move = np.maximum(_per_channel(is_gripper, th.move_deg_s, th.move_mm_s), noise)
    rest = np.maximum(_per_channel(is_gripper, th.rest_deg_s, th.rest_mm_s), noise)
    smooth = low_pass(clean, fps, th.tremor_s)
    return Signal(clean, smooth, sigma, speed, (np.abs(speed) / move).max(axis=1), rest)


def calm_windows(x: np.ndarray, width: int, tol: np.ndarray) -> np.ndarray:
    """(T,) True inside any window of `width` samples in which no channel spans more than `tol` (C,)."""
    out = np.zeros(len(x), bool)
    if len(x) < width:
        return out
    windows = np.lib.stride_tricks.sliding_window_view(x, width, axis=0)  # (T - w + 1, C, w)
    calm = ((windows.max(axis=-1) - windows.min(axis=-1)) <= tol).all(axis=1).astype(float)
    return np.convolve(calm, np.ones(width))[: len(x)] > 0


def moving_runs(
    x: np.ndarray, is_gripper: np.ndarray, fps: int, th: Thresholds, allowed: np.ndarray | None = None
) -> tuple[list[tuple[int, int]], Signal]:
    """Coarse motion runs [start, end) between rests of at least `min_rest_s`, each reaching `move_*`, lasting
    `min_motion_s` and travelling `min_travel_*`; and the prepared signal. `allowed` (T,) marks the samples at
    which the arm can move (in the active pair)."""
    sig = prepare(x, is_gripper, fps, th)
    width = max(3, round(th.min_rest_s * fps))
    tol = np.maximum(_per_channel(is_gripper, th.settle_deg, th.settle_mm), th.noise_factor * sig.sigma)
    calm = calm_windows(sig.x, width, tol) | calm_windows(sig.smooth, width, tol)
    moving = (np.abs(sig.speed) > sig.rest_speed).any(axis=1) & ~calm
    if allowed is not None:
        moving &= allowed
    rest = max(1, round(th.min_rest_s * fps))
    runs: list[tuple[int, int]] = []
    for start, end in _runs(moving):
        if runs and start - runs[-1][1] < rest:
            runs[-1] = (runs[-1][0], end)
        else:
            runs.append((start, end))
    travel_min = np.maximum(_per_channel(is_gripper, th.min_travel_deg, th.min_travel_mm), th.noise_factor * sig.sigma)
    keep = []
    for start, end in runs:
        part = sig.x[start:end]
        if (
            end - start >= round(th.min_motion_s * fps)
            and sig.score[start:end].max() >= 1.0
            and (part.max(axis=0) - part.min(axis=0) >= travel_min).any()
        ):
            keep.append((start, end))
    return keep, sig


def blend_splits(run: tuple[int, int], sig: Signal, fps: int, th: Thresholds) -> list[int]:
    """The samples at which a run is two motions blended into each other (see the module's rule 3)."""
    start, end = run
    shortest = max(2, round(th.min_motion_s * fps))
    s = sig.score[start:end]
    splits, lo = [], 0
    for k in range(shortest, len(s) - shortest):
        if not (s[k] <= s[k - 1] and s[k] < s[k + 1]):
            continue
        if s[k] > th.blend_dip * min(s[lo:k].max(), s[k:].max()):
            continue
        before = sig.x[start + k] - sig.x[start + lo]
        after = sig.x[end - 1] - sig.x[start + k]
        norms = np.linalg.norm(before), np.linalg.norm(after)
        if min(norms) <= 0.25 * max(norms):
            continue  # a small correction: one motion
        turn = np.degrees(np.arccos(np.clip(before @ after / (norms[0] * norms[1]), -1, 1)))
        if th.blend_turn_deg < turn < 180 - th.blend_turn_deg:  # not straight on, nor straight back (out and back)
            splits.append(start + k)
            lo = k
    return splits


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


def change_point(
    y: np.ndarray, first: int, last: int, powers: tuple[float, ...], kernel: np.ndarray
) -> tuple[float, float] | None:
    """The onset t0 (in samples, in [first, last]) shared by every channel of y (n, C), y being a signal
    filtered by `kernel` and each channel a_c + b_c t + c_c max(t - t0, 0)^p (a drifting rest and the rise, its
    own a_c, b_c, c_c) filtered alike, by least squares over t0 on a FIT_STEP grid and p in `powers` (y in noise
    SDs: the maximum-likelihood onset under white noise); and its uncertainty (samples, half-width of the t0
    within LIKELIHOOD_SPAN). None when the window is too short."""
    n, m = len(y), len(kernel) // 2
    t = np.arange(-m, n + len(kernel) - 1 - m, dtype=float)
    t0s = np.arange(first, min(last, n - 3) + FIT_STEP / 2, FIT_STEP)
    if len(t0s) == 0:
        return None
    base = np.linalg.qr(np.stack([np.ones(n), np.arange(n, dtype=float)], axis=1))[0]  # a drifting rest
    centred_y = y - base @ (base.T @ y)
    total = (centred_y**2).sum()
    sse = np.full(len(t0s), np.inf)
    for p in powers:
        rise = np.maximum(t[None, :] - t0s[:, None], 0.0) ** p  # (K, n + len(kernel) - 1)
        rise = np.lib.stride_tricks.sliding_window_view(rise, len(kernel), axis=1) @ kernel[::-1]  # (K, n)
        rise -= (rise @ base) @ base.T
        explained = ((rise @ centred_y) ** 2).sum(axis=1) / np.maximum((rise**2).sum(axis=1), 1e-12)
        sse = np.minimum(sse, total - explained)
    k = int(np.argmin(sse))
    floor = n * SIGMA_FLOOR**2
    span = t0s[n * np.log((np.maximum(sse, 0) + floor) / (max(sse[k], 0) + floor)) <= LIKELIHOOD_SPAN]
    return float(t0s[k]), float(span.max() - span.min()) / 2


def drift_line(x: np.ndarray, sigma: np.ndarray, first: int, start: int, hi: int) -> np.ndarray:
    """(hi - first, C) the rest pose over [first, hi), drifting: a line fitted to the far half of the rest
    [first, start] (the near half may hold a slow start), its slope kept only where it is 3 SEs from zero. It
    picks the channels and the window of the fit; the fit has its own drift term."""
    t = np.arange(first, first + max(3, (start - first) // 2), dtype=float)
    slope = np.polyfit(t, x[first : first + len(t)], 1)[0]
    se = sigma / np.sqrt(((t - t.mean()) ** 2).sum())
    slope = np.where(np.abs(slope) > 3 * se, slope, 0.0)
    intercept = x[first : first + len(t)].mean(axis=0) - slope * t.mean()
    return np.outer(np.arange(first, hi), slope) + intercept


def onset(sig: Signal, lo: int, start: int, hi: int, fps: int, th: Thresholds) -> tuple[float, float] | None:
    """Where the motion coarsely starting at `start` (the speed's crossing) leaves rest, in samples, and its
    uncertainty: `change_point` on the channels that carry the motion, from `fit_before_s` before (at most half
    the rest after `lo`, the previous motion's end) until the departure reaches `fit_sigmas` noise SDs or
    `fit_rise` of its largest (plus the filter's half-width), t0 from `fit_lead_s` before the crossing to
    `fit_lag_s` after it. None when the rest before is too short to fit."""
    first = max((lo + start) // 2, start - round(th.fit_before_s * fps))  # a short rest: half of it each side
    if start - first < 3:
        return None
    sigma = np.maximum(sig.sigma, noise_floor(sig.x[first : start + 1]))  # a hand's tremor may be on this rest only
    departure = (sig.smooth[first:hi] - drift_line(sig.smooth, sigma, first, start, hi)) / sigma
    moving = np.abs(departure).max(axis=0)
    departure = departure[:, moving >= 0.3 * moving.max()]  # the channels that carry the motion
    size = np.abs(departure).max(axis=1)
    kernel = _triangle(_width(th.tremor_s, fps))
    cut = int(np.argmax(size >= min(th.fit_sigmas, th.fit_rise * size.max()))) + 1 + len(kernel) // 2
    cut = max(cut, start - first + 3)
    earliest = max(1, start - first - round(th.fit_lead_s * fps))
    latest = start - first + round(th.fit_lag_s * fps)
    found = change_point(departure[:cut], earliest, latest, th.onset_powers, kernel)
    return None if found is None else (first + found[0], found[1])


def refine(
    run: tuple[int, int], rests: tuple[int, int], sig: Signal, fps: int, th: Thresholds, blends: tuple[bool, bool]
) -> tuple[int, int, float]:
    """Sample-exact [start, end) of a coarse run and the larger boundary uncertainty (s). `rests` bound the
    search (the neighbouring motions); an end that is a blend's split stays where it is."""
    start, end = run
    lo, hi = rests
    first, last, spread = start, end, 0.0
    if not blends[0]:
        found = onset(sig, lo, start, end, fps, th)
        if found is not None:
            first, spread = int(np.floor(found[0] + 1e-6)), found[1]
    if not blends[1]:
        mirrored = Signal(sig.x[::-1], sig.smooth[::-1], sig.sigma, sig.speed[::-1], sig.score[::-1], sig.rest_speed)
        n = len(sig.x)
        found = onset(mirrored, n - hi, n - end, n - start, fps, th)
        if found is not None:
            last = n - int(np.floor(found[0] + 1e-6))
            spread = max(spread, found[1])
    first = min(max(first, lo), end - 1)
    last = max(min(last, hi), first + 1)
    return first, last, spread / fps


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
    coarse, sig = moving_runs(x, is_gripper, fps, th, allowed)
    runs, blended = [], []
    for run in coarse:
        cuts = [run[0], *blend_splits(run, sig, fps, th), run[1]]
        runs += list(itertools.pairwise(cuts))
        blended += [(k > 0, k < len(cuts) - 2) for k in range(len(cuts) - 1)]
    fitted = count is not None and len(runs) != count
    if fitted:
        runs = fit_runs(runs, sig.score, count, fps, th)
        if runs is None:
            return None
        blended = [(False, False)] * len(runs)
    motions: list[Motion] = []
    grip = np.flatnonzero(is_gripper)
    joints = sig.sigma[~is_gripper]
    noise = float(joints.max()) if joints.size else float(sig.sigma.max())
    for i, (start, end) in enumerate(runs):
        lo = max(runs[i - 1][1], motions[-1].end) if motions else 0
        hi = runs[i + 1][0] if i + 1 < len(runs) else len(x)
        first, last, spread = refine((start, end), (lo, hi), sig, fps, th, blended[i])
        events = gripper_events(sig.x[:, grip[0]], first, last, fps, th) if grip.size else ()
        peak = float(sig.score[start:end].max())
        core = tuple(float(v) for v in path_core(sig.speed[first:last]) + first)
        motions.append(Motion(arm, first, last, peak, noise, events, fitted, any(blended[i]), spread, core))
    return motions


def path_core(speed: np.ndarray) -> np.ndarray:
    """(2,) the samples (fractional, from the first) at which a motion's path, the low-passed speed (n, C)
    integrated, covers CORE and 1 - CORE of its length."""
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(speed, axis=1))])
    return np.interp([CORE * path[-1], (1 - CORE) * path[-1]], path, np.arange(len(path), dtype=float))
