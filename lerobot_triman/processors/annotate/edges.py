"""Predecessor relations when no template gives them: the recording's own order, kept (no I/O).

Without a task template the proposal cannot know which order the task requires, so it invents no concurrency:
every two segments that do not overlap in the recording keep their recorded order (a finish-to-start edge from
the earlier to the later), reduced transitively. An edge between segments that share an arm only restates that
the arm did one thing after the other; an edge between segments on disjoint arms may be an artefact of the
operator's serialisation, so it is marked uncertain for a person to confirm or remove.
"""

from collections.abc import Sequence

Interval = tuple[str, tuple[str, ...], int, int]  # (id, arms, start, end), samples [start, end)


def recorded_order(segments: Sequence[Interval]) -> dict[str, list[str]]:
    """Per segment id, the ids it must wait for: transitive reduction of 'ends before the other starts'."""
    before = {a[0]: {b[0] for b in segments if b[3] <= a[2]} for a in segments}
    reduced = {}
    for sid, preds in before.items():
        implied = set().union(*(before[p] for p in preds)) if preds else set()
        reduced[sid] = sorted(preds - implied, key=lambda p: next(s[2] for s in segments if s[0] == p))
    return reduced


def uncertain_edges(segments: Sequence[Interval], after: dict[str, list[str]]) -> dict[str, list[str]]:
    """The edges between segments with no arm in common."""
    arms = {s[0]: set(s[1]) for s in segments}
    return {sid: [p for p in preds if not arms[p] & arms[sid]] for sid, preds in after.items()}


def closure(after: dict[str, list[str]]) -> set[tuple[str, str]]:
    """Every (a, b) such that b must wait for a, directly or through other segments (acyclic input)."""
    reach: dict[str, set[str]] = {}

    def preds(node: str) -> set[str]:
        if node not in reach:
            reach[node] = set()
            for p in after.get(node, []):
                reach[node] |= {p} | preds(p)
        return reach[node]

    return {(p, node) for node in after for p in preds(node)}
