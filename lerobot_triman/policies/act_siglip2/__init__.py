from .configuration_act_siglip2 import ACTSiglip2Config

__all__ = ["ACTSiglip2Config"]
