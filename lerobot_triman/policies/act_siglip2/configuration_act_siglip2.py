"""`act_siglip2`: LeRobot's ACT with a frozen SigLIP 2 vision tower (the TriManPolicy paper's learner)."""

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode
from lerobot.policies.act.configuration_act import ACTConfig


@PreTrainedConfig.register_subclass("act_siglip2")
@dataclass
class ACTSiglip2Config(ACTConfig):
    """Every ACT field and flag, plus the SigLIP 2 tower that replaces ACT's ResNet.

    `siglip2_model`: Hub id or local directory of a SigLIP 2 checkpoint, loaded when training starts.
    `siglip2_vision_config`: the tower's architecture, filled in then and saved with the policy, so a checkpoint
    rebuilds the tower from it and takes its weights from the checkpoint, with no download.
    Images enter the policy in [0, 1]; the tower resizes them to its resolution and normalises them itself. The
    state, the environment state (which ACT's own default passes on in its units) and the actions are standardised.

    `cache_tower_features`: train on the frozen tower's tokens computed once per dataset frame and camera, the
    first time a training batch holds the frame, and kept under `tower_cache_dir` (default
    `$HF_LEROBOT_HOME/cache/act_siglip2_tower`) in `tower_cache_dtype` (`float16`: 2 bytes a value; `int8`: 1
    byte plus a float16 scale per token) for later epochs and runs. Needs the tower frozen and no image
    augmentation; inference always runs the tower."""

    siglip2_model: str = "google/siglip2-base-patch16-256"
    freeze_backbone: bool = True
    siglip2_vision_config: dict[str, Any] | None = None
    pretrained_backbone_weights: str | None = None  # ACT's ResNet option; this policy has no ResNet
    cache_tower_features: bool = False
    tower_cache_dir: str | None = None
    tower_cache_dtype: str = "float16"
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    def __post_init__(self):
        super().__post_init__()
        if self.cache_tower_features and not self.freeze_backbone:
            raise ValueError(
                "--policy.cache_tower_features=true needs a frozen tower: a tower that trains changes its features "
                "every step, so cached ones would be wrong. Drop one of --policy.freeze_backbone=false and "
                "--policy.cache_tower_features=true."
            )
        if self.cache_tower_features and self.normalization_mapping.get("VISUAL") != NormalizationMode.IDENTITY:
            raise ValueError(
                "--policy.cache_tower_features=true needs images to reach the tower as the dataset stores them "
                "(VISUAL normalisation IDENTITY, the default): the cache holds the tokens of the stored frames."
            )
