"""The vectorised construction against the per-sample reference reading of the paper's rules."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from lerobot_triman.processors.dats.construct import Piece, gap_pieces, resample
from lerobot_triman.processors.dats.graph import EpisodeGraph, Segment

from .reference import expected_sources


@st.composite
def piece_sets(draw):
    """Pieces of one stream group: raw intervals on half-tick times, placed without overlap on the new clock,
    each new interval up to two ticks longer than its raw one (tick rounding)."""
    fps = draw(st.sampled_from([50, 30, 20]))
    raw_len = draw(st.integers(1, 200))
    pieces, cursor = [], draw(st.integers(0, 30))
    for _ in range(draw(st.integers(0, 5))):
        start = draw(st.integers(0, raw_len * 200 // fps))  # raw times on half ticks
        seg = Segment("s", ("L",), start / 200, (start + draw(st.integers(1, 300))) / 200)
        new_start = cursor + draw(st.integers(0, 40))
        pieces.append((seg.start_s, seg.end_s, new_start, new_start + seg.duration_ticks))
        cursor = new_start + seg.duration_ticks
    num_out = draw(st.integers(0, cursor * fps // 100 + 10))
    return fps, raw_len, pieces, num_out


@settings(max_examples=200, deadline=None)
@given(piece_sets())
def test_resample_follows_the_sampling_rules(case):
    fps, raw_len, pieces, num_out = case
    result = resample([Piece(*p) for p in pieces], fps, raw_len, num_out)
    nearest, latest = expected_sources(pieces, fps, raw_len, num_out)
    assert result.nearest.tolist() == nearest
    assert result.latest.tolist() == latest


def test_time_map_offset_uses_the_raw_start_time():
    """φ(q) = Δt·s* + (q - s̄): a segment recorded from 3.405 s and scheduled at tick 12 shifts by -3.285 s."""
    piece = Piece(3.405, 3.6, 12, 32)
    assert abs(piece.offset_s - (-3.285)) < 1e-12
    # Output samples 6-15 (0.12-0.30 s) map to raw samples k + 164.25; the piece's raw samples are 171-179.
    assert resample([piece], 50, 400, 16).nearest.tolist() == [0] * 6 + [171, 171, *range(172, 180)]


def test_half_frame_offset_skips_or_duplicates_only_at_seams():
    """At 50 fps an odd-tick offset is half a frame: ties go to the earlier sample, consistently."""
    piece = Piece(0.33, 1.33, 0, 100)  # offset -0.33 s = -16.5 frames
    result = resample([piece], 50, 200, 60)
    assert result.nearest[:4].tolist() == [17, 17, 18, 19]  # 16.5 -> 17 (16 is outside the piece), 17.5 -> 17
    assert result.nearest[-1] == 66 and result.latest[:3].tolist() == [0, 17, 18]
    assert result.seams == {"skipped": 1, "duplicated": 1}  # 65.5 -> 65: frame 66 shows only in the hold after


def test_initial_values_before_and_holds_between_and_after():
    pieces = [Piece(1.0, 1.1, 10, 20), Piece(2.0, 2.1, 40, 50)]  # 5 raw frames each at 50 fps
    result = resample(pieces, 50, 200, 40)
    expected = [0] * 5 + [50, 51, 52, 53, 54] + [54] * 10 + [100, 101, 102, 103, 104] + [104] * 15
    assert result.nearest.tolist() == expected and result.latest.tolist() == expected


def test_gap_pieces_are_the_active_runs():
    graph = EpisodeGraph(
        0, (Segment("a", ("L",), 1.0, 2.0), Segment("b", ("R",), 1.5, 3.0), Segment("c", ("O",), 5.0, 6.0))
    )
    assert gap_pieces(graph) == [Piece(1.0, 3.0, 0, 200), Piece(5.0, 6.0, 200, 300)]
    result = resample(gap_pieces(graph), 50, 400, 150)
    assert np.array_equal(result.nearest, np.r_[np.arange(50, 150), np.arange(250, 300)])
