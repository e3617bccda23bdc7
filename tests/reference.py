"""An independent, per-sample reading of the paper's construction rules (Sec. III-E), in exact arithmetic.

Slow and simple on purpose: tests compare the vectorised `construct` module and whole written datasets to it.
"""

from fractions import Fraction


def exact(seconds: float) -> Fraction:
    return Fraction(str(seconds))


def expected_sources(pieces, fps: int, raw_len: int, num_out: int):
    """(nearest, latest) raw sample per output sample. `pieces`: (raw_start_s, raw_end_s, new_start_tick,
    new_end_tick) of one stream group, not overlapping on the new clock."""
    pieces = sorted(pieces, key=lambda p: p[2])
    nearest, latest = [], []
    for k in range(num_out):
        tau = Fraction(k, fps)
        held = 0  # initial values before the first piece
        current = None
        for raw_start, raw_end, new_start, new_end in pieces:
            if Fraction(new_end, 100) <= tau:
                own = _raw_samples(raw_start, raw_end, fps, raw_len)
                held = own[-1] if own else held
            elif Fraction(new_start, 100) <= tau:
                current = (raw_start, raw_end, new_start)
                break
            else:
                break
        if current is None:
            nearest.append(held)
            latest.append(held)
            continue
        raw_start, raw_end, new_start = current
        own = _raw_samples(raw_start, raw_end, fps, raw_len)
        if not own:
            nearest.append(held)
            latest.append(held)
            continue
        q = tau - (Fraction(new_start, 100) - exact(raw_start))
        nearest.append(min(own, key=lambda i: (abs(Fraction(i, fps) - q), i)))
        before = [i for i in own if Fraction(i, fps) <= q]
        latest.append(before[-1] if before else held)
    return nearest, latest


def _raw_samples(raw_start: float, raw_end: float, fps: int, raw_len: int) -> list[int]:
    return [i for i in range(raw_len) if exact(raw_start) <= Fraction(i, fps) < exact(raw_end)]
