"""Which compressed packet shows each output frame of a camera when video is copied, not re-encoded (no I/O).

A decoder that is given a source keyframe's packet and then the packets that follow it in the source shows exactly
the source's frames. So an output frame copies its source frame's packet when that packet is a keyframe (a hold of
a keyframe repeats it) or when it continues the chain the output's decoder has just decoded (source frame i + 1
after i). Every other frame is re-encoded, starting with a keyframe: consecutive source frames as one run (a
"smart cut", which lasts until the next source keyframe), a held frame once, its keyframe packet then repeated.
"""

from dataclasses import dataclass

import numpy as np

COPIED = -1  # `run` of an output frame whose packet is the source's own


@dataclass(frozen=True)
class PacketPlan:
    """Per output frame: the source frame shown, and the re-encoded run and position of its packet (`run` is
    COPIED where the source packet is used). `runs` lists each run's source frames; its first is a keyframe."""

    source: np.ndarray  # int64 (num_out,)
    run: np.ndarray  # int64 (num_out,)
    position: np.ndarray  # int64 (num_out,)
    runs: list[list[int]]

    def counts(self) -> dict[str, int]:
        """Output frames that copy a source packet, repeat the previous frame's source packet (a held keyframe),
        or show a re-encoded packet (repeats of a re-encoded keyframe included)."""
        copied = self.run == COPIED
        repeat = np.zeros_like(copied)
        repeat[1:] = copied[1:] & copied[:-1] & (self.source[1:] == self.source[:-1])
        return {
            "copied": int(np.sum(copied & ~repeat)),
            "repeated": int(np.sum(repeat)),
            "reencoded": int(np.sum(~copied)),
        }


def plan_packets(source: np.ndarray, keyframes: np.ndarray) -> PacketPlan:
    """`source[k]`: the source frame output frame k shows; `keyframes[i]`: whether source frame i's packet is a
    keyframe. Frames of one source episode, whose packets are in presentation order (no reordering)."""
    source = np.asarray(source, dtype=np.int64)
    run = np.full(len(source), COPIED, dtype=np.int64)
    position = np.zeros(len(source), dtype=np.int64)
    runs: list[list[int]] = []
    decoded = None  # the source frame after which the output's decoder state equals the source's, if any
    for k, s in enumerate(source.tolist()):
        if keyframes[s] or (decoded is not None and s == decoded + 1):
            decoded = s
            continue
        decoded = None
        current = runs[-1] if runs and run[k - 1] == len(runs) - 1 else None
        if current is not None and s == current[-1] + 1:
            current.append(s)
        elif not (current is not None and current == [s]):  # a held re-encoded keyframe repeats its packet
            runs.append([s])
        run[k] = len(runs) - 1
        position[k] = runs[-1].index(s)
    return PacketPlan(source, run, position, runs)
