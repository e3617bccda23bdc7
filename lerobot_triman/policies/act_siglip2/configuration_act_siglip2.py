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
    Images enter the policy in [0, 1]; the tower resizes them to its resolution and normalises them itself."""

    siglip2_model: str = "google/siglip2-base-patch16-256"
    freeze_backbone: bool = True
    siglip2_vision_config: dict[str, Any] | None = None
    pretrained_backbone_weights: str | None = None  # ACT's ResNet option; this policy has no ResNet
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )
