"""Errors a person fixes by hand, which print as their message alone when nothing catches them.

Stock LeRobot commands (`lerobot-teleoperate`, `lerobot-record`, ...) let a device's `connect()` errors reach the
interpreter, which prints a traceback above the one line that says what to do ("arm left: CAN interface
'can_left' not found; ... Fix: ..."). The plugin's errors of that kind derive from `FixableError`; once
`install_short_tracebacks` has run, an uncaught one prints as `<command>: error: <message>` (exit status 1, as
before); TRIMAN_TRACEBACK=1 prints the traceback too. So does one that another error was raised from (draccus
wraps a config's `__post_init__` errors in `ParsingError`s). Every other exception prints as Python prints it.
"""

import os
import sys
from pathlib import Path

TRACEBACK_ENV = "TRIMAN_TRACEBACK"


class FixableError(Exception):
    """Mixed into an error whose message names what is wrong, where, and how to fix it."""


def short_excepthook(kind, value, tb) -> None:
    """`sys.excepthook`: a `FixableError`, or an error raised from one, as the `FixableError`'s message, unless
    TRIMAN_TRACEBACK is set; anything else as the hook this one replaced prints it."""
    fixable = value
    while fixable is not None and not isinstance(fixable, FixableError):
        fixable = fixable.__cause__
    if fixable is not None and not os.environ.get(TRACEBACK_ENV):
        command = Path(sys.argv[0]).name or "python"
        print(f"{command}: error: {fixable}\n({TRACEBACK_ENV}=1 also prints where it was raised)", file=sys.stderr)
        return
    short_excepthook.previous(kind, value, tb)


def install_short_tracebacks() -> None:
    """Make `short_excepthook` the interpreter's hook (once; the replaced hook handles every other exception)."""
    if sys.excepthook is not short_excepthook:
        short_excepthook.previous = sys.excepthook
        sys.excepthook = short_excepthook
