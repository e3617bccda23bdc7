"""Leader-arm recordings as a person makes them, for measuring `lerobot-dats-annotate` out of sample.

Nothing here comes from the scripted operator or from the detector's model of motion. Tasks are random segment
graphs (4-8 segments, one or two arms each, random prerequisites); each episode serialises its task in a random
order consistent with the prerequisites, one arm pair at a time as one operator must, and draws every motion anew:

- velocity profiles the detector does not model: skewed (peak speed early or late), two overlapping strokes, an
  overshoot with its correction, a small corrective stroke at the end (each correction starting before the main
  stroke has stopped, as corrective submovements do); each joint starts up to 60 ms after the first;
- blends: with probability `blend`, an arm's next segment starts while its previous one still moves (no rest
  between; the true boundary is the clean command's speed minimum);
- on the leaders a hand holds (the driven pair): a sag of up to `drift_deg_s` per joint whose rate wanders over
  3-10 s,
  tremor of `tremor_deg` RMS at 7-11 Hz that goes on through every onset, and single-sample jitter spikes;
- on every leader: white encoder noise of SD `noise_deg` (deg, and mm on the gripper), 0.001 quantisation;
- frames dropped (their timestamps leave gaps) and frames repeated (the previous reading again).

Units: joints in degrees, the gripper in millimetres, times in seconds. The ground truth is a reviewed sidecar line
whose boundaries follow the paper's rule on the clean command (the last sample within REST_TOL of the rest pose,
and one sample past the first sample back within it), a blend's at the clean command's speed minimum.
"""

from dataclasses import dataclass, field

import numpy as np

ARMS = ("L", "R", "O")
PAIRS = (frozenset("LR"), frozenset("LO"), frozenset("RO"))
CHANNELS = 7  # six joints, then the gripper
HOME = np.array([0.0, 60.0, -60.0, 0.0, 20.0, 0.0, 30.0])
REST_TOL = 0.001  # deg (mm): a clean command this close to its pose is at rest (the encoder's resolution)


@dataclass(frozen=True)
class Conditions:
    noise_deg: float = 0.03  # encoder white noise, SD (deg; mm on the gripper)
    drift_deg_s: float = 0.3  # the fastest sag of a resting hand, per joint
    tremor_deg: float = 0.1  # RMS tremor on a held leader, through onsets
    jitter: float = 0.002  # chance per sample of a one-sample spike on a held leader (0.05-0.2 deg)
    blend: float = 0.2  # chance that an arm's next segment blends into its previous one
    drop: float = 0.01  # share of frames dropped (gaps in the timestamps)
    repeat: float = 0.01  # share of frames that repeat the previous reading


@dataclass(frozen=True)
class TaskSegment:
    id: str
    arms: tuple[str, ...]
    after: tuple[str, ...]


@dataclass
class Episode:
    commands: dict[str, np.ndarray]  # per arm (T, 7)
    timestamps: np.ndarray  # (T,) s
    pairs: list[frozenset[str]]  # the driven pair per sample
    truth: dict  # a reviewed sidecar line
    blends: set[str] = field(default_factory=set)  # the segments that blend into their neighbour


def random_task(rng: np.random.Generator) -> list[TaskSegment]:
    """4-8 segments, a fifth of them on two arms, each waiting for an earlier one with probability 0.35."""
    segments: list[TaskSegment] = []
    for k in range(int(rng.integers(4, 9))):
        arms = tuple(sorted(rng.choice(ARMS, 2 if rng.random() < 0.2 else 1, replace=False).tolist()))
        after = tuple(s.id for s in segments if rng.random() < 0.35)
        segments.append(TaskSegment(f"s{k}", arms, after))
    return segments


def min_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def profile(duration: float, rng: np.random.Generator):
    """A human-like position share over u in [0, 1] for a motion of `duration` s (0 before, its final value
    after, not always 1 at u = 1), and the u at which it ends (a corrective stroke ends after u = 1)."""
    kind = rng.integers(4)
    if kind == 0:  # skewed: the peak speed early or late
        a = rng.uniform(0.55, 1.6)
        return (lambda u: min_jerk(np.clip(u, 0, 1) ** a)), 1.0
    if kind == 1:  # two overlapping strokes
        w, lag = rng.uniform(0.4, 0.7), rng.uniform(0.2, 0.4)
        return (lambda u: w * min_jerk(u / (1 - lag)) + (1 - w) * min_jerk((u - lag) / (1 - lag))), 1.0
    if kind == 2:  # overshoot, and the correction back overlapping its end
        over, at = rng.uniform(0.03, 0.1), rng.uniform(0.65, 0.8)
        back = at * rng.uniform(0.85, 0.95)
        return (lambda u: (1 + over) * min_jerk(u / at) - over * min_jerk((u - back) / (1 - back))), 1.0
    # a corrective stroke of 3-8 % of the travel, 0.15-0.35 s long, starting as the main one slows down
    late, fix, overlap = rng.uniform(0.15, 0.35) / duration, rng.uniform(0.03, 0.08), rng.uniform(0.03, 0.1)
    return (lambda u: (1 - fix) * min_jerk(u) + fix * min_jerk((u - 1 + overlap) / late)), 1 - overlap + late


def stroke(t: np.ndarray, start: float, duration: float, delta: np.ndarray, seed: int) -> tuple[np.ndarray, int, int]:
    """(T, 7) one arm's change of command over a motion starting at `start` (s): one profile (drawn from `seed`:
    the arms of one segment carry one object, so they share it), each joint lagging up to 60 ms and lasting
    +-10 %; and the motion's first and last samples off rest (a channel that travels 1 deg (mm) or more, more than
    REST_TOL from the start and end poses)."""
    shared = np.random.default_rng(seed)
    share, _ = profile(duration, shared)
    stretch = shared.uniform(0.9, 1.1, CHANNELS)  # shared too: arms carrying one object stop together
    lags = np.random.default_rng([seed, int(abs(delta).sum() * 1000)]).uniform(0, 0.06, CHANNELS)
    lags[np.argmax(np.abs(delta))] = 0.0
    out = np.zeros((len(t), CHANNELS))
    for c in range(CHANNELS):
        out[:, c] = share((t - start - lags[c]) / (duration * stretch[c])) * delta[c]
    big = np.abs(delta) >= 1.0  # the channels that carry the motion (the others drift by under a degree)
    off = (np.abs(out[:, big]) > REST_TOL).any(axis=1) & (np.abs(out[:, big] - out[-1, big]) > REST_TOL).any(axis=1)
    moving = np.flatnonzero(off)
    return out, int(moving[0]), int(moving[-1])


def travel(rng: np.random.Generator) -> np.ndarray:
    """A motion's change per channel: 2-4 joints by 8-40 deg, the others by under 2 deg; the gripper by 10-40 mm
    half the time."""
    delta = rng.uniform(-2, 2, CHANNELS)
    delta[-1] = 0.0
    joints = rng.choice(6, int(rng.integers(2, 5)), replace=False)
    delta[joints] = rng.choice([-1, 1], len(joints)) * rng.uniform(8, 40, len(joints))
    if rng.random() < 0.5:
        delta[-1] = rng.choice([-1, 1]) * rng.uniform(10, 40)
    return delta


def serialise(task: list[TaskSegment], rng: np.random.Generator) -> list[tuple[frozenset[str], list[TaskSegment]]]:
    """A random topological order cut into phases, each driven by one pair."""
    done, order, left = set(), [], list(task)
    while left:
        ready = [s for s in left if set(s.after) <= done]
        pick = ready[int(rng.integers(len(ready)))]
        order.append(pick)
        done.add(pick.id)
        left.remove(pick)
    phases: list[tuple[frozenset[str], list[TaskSegment]]] = []
    for s in order:
        if phases and set(s.arms) <= phases[-1][0]:
            phases[-1][1].append(s)
            continue
        pair = [p for p in PAIRS if set(s.arms) <= p]
        phases.append((pair[int(rng.integers(len(pair)))], [s]))
    return phases


def episode(task: list[TaskSegment], seed: int, conditions: Conditions, fps: int = 50) -> Episode:
    """One recording of `task`: clean commands by schedule, then the hand's and the encoder's signals."""
    rng = np.random.default_rng(seed)
    plan, length = timeline(task, rng, conditions)
    t = np.arange(round(length * fps)) / fps
    pose = {arm: HOME + rng.uniform(-15, 15, CHANNELS) for arm in ARMS}
    clean = {arm: np.tile(pose[arm], (len(t), 1)) for arm in ARMS}
    bounds: dict[str, list[float]] = {}
    for sid, arms, start, duration in plan["motions"]:
        shared = int(rng.integers(2**31))
        lags = rng.uniform(0, 0.1, len(arms)) if len(arms) > 1 else np.zeros(1)
        lags -= lags.min()
        first, last = len(t), 0
        for arm, lag in zip(arms, lags, strict=True):
            change, a, b = stroke(t, start + lag, duration, travel(rng), shared)
            clean[arm] += change
            first, last = min(first, a), max(last, b)
        bounds[sid] = [(first - 1) / fps, (last + 2) / fps]  # the paper's rule: the last sample at rest, [start, end)
    blends: set[str] = set()
    for first, second, arm in plan["blends"]:
        lo, hi = bounds[second][0], bounds[first][1]
        if hi <= lo:
            continue
        window = (t >= lo) & (t <= hi)
        speed = np.linalg.norm(np.gradient(clean[arm][:, :6], axis=0), axis=1)
        split = float(t[window][np.argmin(speed[window])])
        bounds[first][1] = bounds[second][0] = split
        blends |= {first, second}
    pairs = [plan["pairs"][int(np.searchsorted(plan["switches"], x, side="right")) - 1] for x in t]
    commands = {arm: clean[arm] + hand(arm, t, pairs, rng, conditions) for arm in ARMS}
    for arm in ARMS:
        commands[arm] = np.round(commands[arm] + rng.normal(0, conditions.noise_deg, commands[arm].shape), 3)
    keep = rng.random(len(t)) >= conditions.drop
    keep[0] = keep[-1] = True
    repeat = np.flatnonzero(rng.random(len(t)) < conditions.repeat)
    for arm in ARMS:
        commands[arm][repeat[repeat > 0]] = commands[arm][repeat[repeat > 0] - 1]
        commands[arm] = commands[arm][keep]
    truth = {"episode_index": 0, "status": "reviewed", "segments": truth_segments(task, bounds)}
    return Episode(commands, t[keep], [p for p, k in zip(pairs, keep, strict=True) if k], truth, blends)


def truth_segments(task: list[TaskSegment], bounds: dict[str, list[float]]) -> list[dict]:
    """The ground truth's segments: the task's prerequisites, and each arm's previous segment (an arm's motions
    chain its poses, so their order is fixed)."""
    previous: dict[str, str] = {}
    out = []
    for s in sorted(task, key=lambda s: bounds[s.id][0]):
        after = sorted({*s.after, *(previous[a] for a in s.arms if a in previous)})
        start, end = (round(float(v), 4) for v in bounds[s.id])
        out.append({"id": s.id, "arms": list(s.arms), "start": start, "end": end, "after": after})
        previous |= dict.fromkeys(s.arms, s.id)
    return out


def timeline(task: list[TaskSegment], rng: np.random.Generator, conditions: Conditions):
    """When each segment moves (s): phases 1-3 s apart, the pair's arms working side by side, 0.2-1.5 s pauses
    (0.2-0.6 s of reaction after a prerequisite on the other arm), some segments blending into the arm's previous
    one. Returns the plan and the episode's length."""
    free = {arm: 0.5 for arm in ARMS}  # when each arm may start again
    last: dict[str, tuple[str, float, float, int]] = {}  # arm -> (segment, start, duration, arm count)
    ends: dict[str, float] = {}
    motions, blends, pairs, switches = [], [], [], []
    clock = rng.uniform(0.5, 1.5)
    for pair, segments in serialise(task, rng):
        if pairs:
            clock = max(ends.values()) + rng.uniform(1.0, 3.0)
        pairs.append(pair)
        switches.append(0.0 if len(switches) == 0 else clock)
        for s in segments:
            start = max([clock, *(free[a] for a in s.arms)])
            start = max([start, *(ends[p] + rng.uniform(0.2, 0.6) for p in s.after)])
            duration = rng.uniform(0.8, 2.5)
            previous = [last[a] for a in s.arms if a in last]
            if (
                len(s.arms) == 1
                and previous
                and previous[0][3] == 1
                and rng.random() < conditions.blend
                and all(ends[p] <= previous[0][1] + previous[0][2] * 0.75 for p in s.after)
                and previous[0][1] + previous[0][2] >= start - 1.0
            ):
                start = previous[0][1] + previous[0][2] * rng.uniform(0.75, 0.9)
                blends.append((previous[0][0], s.id, s.arms[0]))
            else:
                start += rng.uniform(0.2, 1.5) if previous else 0.0
            motions.append((s.id, s.arms, start, duration))
            end = start + duration * 1.25  # strokes may run up to 25 % over
            ends[s.id] = end
            for a in s.arms:
                free[a], last[a] = end, (s.id, start, duration, len(s.arms))
    return {"motions": motions, "blends": blends, "pairs": pairs, "switches": np.array(switches)}, max(
        ends.values()
    ) + rng.uniform(1.0, 2.0)


def hand(arm: str, t: np.ndarray, pairs: list[frozenset[str]], rng: np.random.Generator, c: Conditions) -> np.ndarray:
    """(T, 7) what a hand on the leader adds where the arm is in the driven pair: sag, tremor, jitter spikes."""
    held = np.array([arm in p for p in pairs], float)[:, None]
    fps = 1 / (t[1] - t[0])
    periods = rng.uniform(3, 10, (3, CHANNELS))  # the sag's rate wanders smoothly, within +-drift_deg_s
    waves = np.sin(2 * np.pi * t[:, None, None] / periods + rng.uniform(0, 2 * np.pi, (3, CHANNELS))).sum(axis=1)
    rate = c.drift_deg_s * waves / 3 * (rng.random(CHANNELS) < 0.5)
    sag = np.cumsum(rate * held, axis=0) / fps
    tremor = oscillation(len(t), fps, rng) * c.tremor_deg
    tremor[:, -1] /= 3
    spikes = (rng.random((len(t), CHANNELS)) < c.jitter) * rng.choice([-1, 1], (len(t), CHANNELS))
    spikes = spikes * rng.uniform(0.05, 0.2, (len(t), CHANNELS))
    return sag + (tremor + spikes) * held


def oscillation(n: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 7) unit-RMS tremor: white noise through a resonator at 7-11 Hz (bandwidth about 2 Hz)."""
    f, r = rng.uniform(7, 11), np.exp(-np.pi * 2.0 / fps)
    a1, a2 = 2 * r * np.cos(2 * np.pi * f / fps), -(r**2)
    e = rng.normal(size=(n + 100, CHANNELS))
    y = np.zeros_like(e)
    for k in range(2, len(e)):
        y[k] = a1 * y[k - 1] + a2 * y[k - 2] + e[k]
    y = y[100:]
    return y / y.std(axis=0)
