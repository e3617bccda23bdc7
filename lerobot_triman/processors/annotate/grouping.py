"""From per-arm motions to proposed segments: which motions of different arms are one multi-arm segment (no I/O).

Two motions of different arms are coupled (one segment holding both arms, the paper's multi-arm segment) when
their cores (the middle of each path, `Motion.core`) start within `tolerance_s` of each other and end within
`tolerance_s` of each other, and the motions overlap for at least `min_overlap` of their union: two arms carrying
one object move together. The cores, not the boundaries, are compared: an arm whose last degree is slow to settle
ends late though it moved with the other. Coupling is transitive (three
arms can share a segment) but never makes a segment overlap another motion of one of its arms. One operator
drives at most two arms at once, so anything else that moved at the same time stays separate and in the order
the recording has; a task template (`templates.py`) overrides this heuristic.
"""

from dataclasses import dataclass

from .activity import Motion


@dataclass(frozen=True)
class Coupling:
    tolerance_s: float = 0.15
    min_overlap: float = 0.6


@dataclass(frozen=True)
class Proposed:
    """A proposed segment: the motions it is made of, in samples [start, end)."""

    motions: tuple[Motion, ...]

    @property
    def arms(self) -> tuple[str, ...]:
        return tuple(m.arm for m in self.motions)

    @property
    def start(self) -> int:
        return min(m.start for m in self.motions)

    @property
    def end(self) -> int:
        return max(m.end for m in self.motions)


def couples(a: Motion, b: Motion, fps: int, c: Coupling) -> bool:
    tol = c.tolerance_s * fps
    overlap = min(a.end, b.end) - max(a.start, b.start)
    union = max(a.end, b.end) - min(a.start, b.start)
    return (
        a.arm != b.arm
        and abs(a.core[0] - b.core[0]) <= tol
        and abs(a.core[1] - b.core[1]) <= tol
        and overlap >= c.min_overlap * union
    )


def group_motions(motions: list[Motion], fps: int, coupling: Coupling = Coupling()) -> list[Proposed]:
    """Segments in time order: coupled motions merged, every other motion alone."""
    ordered = sorted(motions, key=lambda m: (m.start, m.end, m.arm))
    groups: list[list[Motion]] = []
    for motion in ordered:
        for group in groups:
            if any(couples(member, motion, fps, coupling) for member in group) and _fits([*group, motion], ordered):
                group.append(motion)
                break
        else:
            groups.append([motion])
    return sorted((Proposed(tuple(sorted(g, key=lambda m: m.arm))) for g in groups), key=lambda p: (p.start, p.arms))


def _fits(group: list[Motion], motions: list[Motion]) -> bool:
    """The group's span, held by all its arms, overlaps no other motion of those arms, and it uses each arm once."""
    arms = [m.arm for m in group]
    if len(set(arms)) < len(arms):
        return False
    start, end = min(m.start for m in group), max(m.end for m in group)
    return not any(m.arm in arms and m not in group and min(end, m.end) > max(start, m.start) for m in motions)
