"""Robots of lerobot-triman; importing this package registers their config types with LeRobot."""

from .triman_piper import TriManPiper, TriManPiperConfig

__all__ = ["TriManPiper", "TriManPiperConfig"]
