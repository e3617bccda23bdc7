"""Policies of lerobot-triman; importing this package registers their config types (the models load lazily)."""

from .act_siglip2 import ACTSiglip2Config

__all__ = ["ACTSiglip2Config"]
