from .config_piper_arm import PiperArmConfig
from .piper_arm import PiperArm, PiperArmError

__all__ = ["PiperArm", "PiperArmConfig", "PiperArmError"]
