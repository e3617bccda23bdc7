from .config_triman_piper import TriManPiperConfig
from .triman_piper import TriManPiper

__all__ = ["TriManPiper", "TriManPiperConfig"]
