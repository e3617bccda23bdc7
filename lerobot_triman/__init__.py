"""lerobot-triman: tri-manual imitation learning for LeRobot.

`processors.dats` retimes pairwise-teleoperated demonstrations (the TriManPolicy paper's DATS).
"""

__version__ = "0.1.0"
