"""The simulated suite's names, importable without LeRobot (for the parsers of the commands that offer them)."""

# the keys of sim.tasks.TASK_WORLDS
TASKS = ("bag_tape", "bin_towel", "lid_eraser", "tote_cards", "towel_hang", "tray_hold", "tray_wipe")
STAGINGS = ("task", "paper")  # triman_pairwise.task_scripts: each task's script, or the paper's finer staging
OPERATORS = ("hands", "kind", "paper", "person")  # the keys of triman_pairwise.scripted.STYLES
OBS_TYPES = ("agent_pos", "environment_state_agent_pos", "wrist_view_agent_pos", "wrist_cameras_agent_pos")
VARIATION = ("start_noise_deg", "object_jitter_m", "state_noise", "view_noise_m")  # TriManSimEnv's, per episode
