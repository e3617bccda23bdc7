"""The choices lerobot-dats offers on its command line, kept apart so that its parser imports nothing heavy."""

EXECUTORS = ("local", "slurm")  # where the shard tasks run: here (datatrove's local executor) or on SLURM
VIDEO_MODES = ("auto", "copy", "reencode")  # how video streams are written (see rewrite.choose_video_modes)
