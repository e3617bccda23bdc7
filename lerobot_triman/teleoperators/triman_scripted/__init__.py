from .config_triman_scripted import TriManScriptedConfig
from .triman_scripted import TriManScripted

__all__ = ["TriManScripted", "TriManScriptedConfig"]
