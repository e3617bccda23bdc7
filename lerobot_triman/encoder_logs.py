"""Quieter video encoding for the commands that record or rewrite videos."""

import os


def quiet_svt_av1() -> None:
    """SVT-AV1, LeRobot's default AV1 encoder, logs at the level in SVT_LOG: 1 keeps its errors and leaves out its
    configuration banner and its warnings (a preset past this build's range, thread priorities it may not set).
    A level the user set is kept. Call before the first encoder opens (the library reads it then)."""
    os.environ.setdefault("SVT_LOG", "1")
