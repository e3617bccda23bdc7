"""Teleoperators of lerobot-triman; importing this package registers their config types with LeRobot."""

from .triman_pairwise import TriManPairwise, TriManPairwiseConfig
from .triman_scripted import TriManScripted, TriManScriptedConfig

__all__ = ["TriManPairwise", "TriManPairwiseConfig", "TriManScripted", "TriManScriptedConfig"]
