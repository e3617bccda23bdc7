from .config_triman_pairwise import TriManPairwiseConfig
from .triman_pairwise import TriManPairwise

__all__ = ["TriManPairwise", "TriManPairwiseConfig"]
