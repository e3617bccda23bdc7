"""What the operator is told: a live status line (the pair and each arm's state) and engage / release notices.

`format_status` and `transitions` are pure; `StatusReporter` puts the line on the terminal (rewritten in place
on a TTY, else logged when it changes), in an active rerun recording (`--display_data=true`) under
`teleop/status`, and logs the notices at INFO.
"""

import logging
import sys
import time
from collections.abc import Callable, Mapping

from lerobot_triman.piper_spec import GRIPPER

from .switching import ArmChannel

logger = logging.getLogger(__name__)

RERUN_ENTITY = "teleop/status"


def arm_state(channel: ArmChannel) -> str:
    """'following', 'waiting for the gate (worst: joint_2.pos +35.0 deg)' or 'held'."""
    if channel.leader is None:
        return "held"
    if channel.following:
        return "following"
    if not channel.waiting_for:
        return "waiting for the gate"
    key, off = max(channel.waiting_for.items(), key=lambda item: abs(item[1]))
    return f"waiting for the gate (worst: {key} {off:+.1f} {'mm' if key == GRIPPER else 'deg'})"


def format_status(mode: str | None, on_hold: bool, arms: Mapping[str, ArmChannel]) -> str:
    """One line: the pair in use (or the hold) and every arm's state, with the leader channel it follows."""
    head = f"HOLD (resume engages {mode})" if on_hold else (mode or "starting")
    parts = [f"{arm} {arm_state(c)}" + (f" ({c.leader})" if c.leader else "") for arm, c in arms.items()]
    return f"triman_pairwise {head} | " + " | ".join(parts)


def transitions(before: Mapping[str, tuple], after: Mapping[str, tuple]) -> list[str]:
    """Engage and release notices between two ticks; states are arm -> (leader or None, following)."""
    notices = []
    for arm, (leader, following) in after.items():
        old_leader, old_following = before.get(arm, (None, False))
        if old_leader is not None and old_leader != leader:
            notices.append(f"arm {arm} released from leader {old_leader}: it holds its last command")
        if following and not (old_following and old_leader == leader):
            notices.append(f"arm {arm} engaged: it follows leader {leader}")
    return notices


def snapshot(arms: Mapping[str, ArmChannel]) -> dict[str, tuple]:
    return {arm: (c.leader, c.following) for arm, c in arms.items()}


class StatusReporter:
    """Shows the status line at most every `tty_every_s` on a TTY (rewritten with '\\r'), else logs it when it
    changes at most every `log_every_s`; mirrors it to rerun when a recording is active."""

    def __init__(
        self,
        stream=None,
        *,
        tty_every_s: float = 0.2,
        log_every_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = tty_every_s if self.tty else log_every_s
        self.clock = clock
        self._shown, self._shown_at, self._states = None, -float("inf"), {}
        self._line_open = False

    def update(self, mode: str | None, on_hold: bool, arms: Mapping[str, ArmChannel]) -> None:
        """Call once per tick with the switch's state."""
        states = snapshot(arms)
        for notice in transitions(self._states, states):
            self._end_line()
            logger.info("triman_pairwise: %s", notice)
            _rerun_log(notice, "INFO")
        self._states = states
        text = format_status(mode, on_hold, arms)
        now = self.clock()
        if text == self._shown or now - self._shown_at < self.every_s:
            return
        self._shown, self._shown_at = text, now
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
            self.stream.flush()
            self._line_open = True
        else:
            logger.info(text)
        _rerun_log(text, "DEBUG")

    def _end_line(self) -> None:
        if self._line_open:
            self.stream.write("\r\x1b[K")
            self._line_open, self._shown = False, None  # shown again at the next update

    def close(self) -> None:
        if self._line_open:
            self.stream.write("\n")
            self.stream.flush()
            self._line_open = False


def _rerun_log(text: str, level: str) -> None:
    """Log to rerun when a recording is active (rerun is imported only by whoever started one). A failing viewer
    must not stop teleoperation: it is logged at DEBUG."""
    rr = sys.modules.get("rerun")
    try:
        if rr is not None and rr.get_global_data_recording() is not None:
            rr.log(RERUN_ENTITY, rr.TextLog(text, level=level))
    except Exception as exc:
        logger.debug("triman_pairwise: rerun status log failed (%s)", exc)
