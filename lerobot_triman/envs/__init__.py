"""Environments of lerobot-triman; importing this package registers their config types with LeRobot."""

from .triman_sim import TriManSimEnv, TriManSimEnvConfig

__all__ = ["TriManSimEnv", "TriManSimEnvConfig"]
