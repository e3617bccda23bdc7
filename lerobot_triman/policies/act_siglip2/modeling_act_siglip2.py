"""ACT with a SigLIP 2 vision tower: ACT's model, loss, chunking and temporal ensembling, another image backbone.

ACT's contract for a backbone: `backbone(img)` returns `{"feature_map": (B, C, h, w)}`; a 1x1 convolution maps C
to the transformer width and each camera contributes h*w tokens. The tower's patch tokens are that feature map.
"""

import math

import torch
import torch.nn.functional as F
from lerobot.policies.act.modeling_act import ACTPolicy
from torch import Tensor, nn

from .configuration_act_siglip2 import ACTSiglip2Config

MEAN = STD = 0.5  # SigLIP 2 normalisation

# The architecture fields of a Siglip2VisionConfig that a checkpoint stores to rebuild its tower.
VISION_CONFIG_KEYS = (
    "hidden_size",
    "intermediate_size",
    "num_hidden_layers",
    "num_attention_heads",
    "num_channels",
    "patch_size",
    "hidden_act",
    "layer_norm_eps",
    "attention_dropout",
    "num_patches",
)


def build_tower(config: ACTSiglip2Config) -> nn.Module:
    """The tower from the saved architecture (weights come with the checkpoint), else pretrained from
    `siglip2_model` (recording its architecture in the config)."""
    from transformers import Siglip2VisionConfig, Siglip2VisionModel

    if config.siglip2_vision_config:
        return Siglip2VisionModel(Siglip2VisionConfig(**config.siglip2_vision_config))
    tower = Siglip2VisionModel.from_pretrained(config.siglip2_model)
    config.siglip2_vision_config = {k: getattr(tower.config, k) for k in VISION_CONFIG_KEYS}
    return tower


class Siglip2Backbone(nn.Module):
    """Images (B, 3, H, W) in [0, 1] -> SigLIP 2 patch tokens as a feature map (B, hidden, g, g)."""

    def __init__(self, config: ACTSiglip2Config):
        super().__init__()
        self.tower = build_tower(config)
        vision = self.tower.config
        self.patch = vision.patch_size
        self.grid = math.isqrt(vision.num_patches)  # 16 for base-patch16-256: 256 px, 256 tokens
        self.hidden_size = vision.hidden_size
        self.frozen = config.freeze_backbone
        if self.frozen:
            self.tower.requires_grad_(False)
            self.tower.eval()

    def train(self, mode: bool = True) -> "Siglip2Backbone":
        super().train(mode)
        if self.frozen:
            self.tower.eval()  # a frozen tower never leaves eval mode (no dropout)
        return self

    def preprocess_settings(self) -> dict:
        """What the tokens depend on besides the image and the tower (part of the tower cache's fingerprint)."""
        return {"side": self.grid * self.patch, "resize": "bilinear-antialias", "mean": MEAN, "std": STD}

    def tokens(self, img: Tensor) -> Tensor:
        """Images (B, 3, H, W) in [0, 1] -> patch tokens (B, grid * grid, hidden)."""
        b, side, p = img.shape[0], self.grid * self.patch, self.patch
        x = F.interpolate(img, size=(side, side), mode="bilinear", antialias=True, align_corners=False)
        x = (x - MEAN) / STD
        patches = x.reshape(b, 3, self.grid, p, self.grid, p).permute(0, 2, 4, 3, 5, 1).reshape(b, -1, p * p * 3)
        mask = torch.ones(b, self.grid * self.grid, dtype=torch.long, device=img.device)
        shapes = torch.tensor([[self.grid, self.grid]] * b, device=img.device)
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.frozen):
            return self.tower(pixel_values=patches, pixel_attention_mask=mask, spatial_shapes=shapes).last_hidden_state

    def forward(self, img: Tensor) -> dict[str, Tensor]:
        """Images (B, 3, H, W), or the tower's tokens (B, N, hidden) from the cache -> (B, hidden, grid, grid)."""
        tokens = img if img.ndim == 3 else self.tokens(img)
        b = tokens.shape[0]
        return {"feature_map": tokens.transpose(1, 2).reshape(b, self.hidden_size, self.grid, self.grid)}


class ACTSiglip2Policy(ACTPolicy):
    """`--policy.type=act_siglip2`. A frozen tower is outside the optimizer (ACT's parameter groups keep only
    parameters that require gradients).

    With `cache_tower_features` and a dataset (`lerobot-train` passes its metadata as `dataset_meta`), training
    batches take the tower's tokens from the cache by their `index` (running the tower once on frames no batch
    held before, to store theirs) instead of running the tower every step; anything else
    (inference, a batch without `index`, a policy loaded without a dataset) runs the tower as usual. The cache is
    not part of the policy's state: a checkpoint is an ordinary act_siglip2 checkpoint."""

    config_class = ACTSiglip2Config
    name = "act_siglip2"

    def __init__(self, config: ACTSiglip2Config, dataset_meta=None, **kwargs):
        super().__init__(config, **kwargs)
        self.tower_cache = None
        if config.image_features:
            self.model.backbone = Siglip2Backbone(config)
            self.model.encoder_img_feat_input_proj = nn.Conv2d(
                self.model.backbone.hidden_size, config.dim_model, kernel_size=1
            )
            if config.cache_tower_features and dataset_meta is not None:
                from .tower_cache import open_or_create

                cameras = list(config.image_features)
                self.tower_cache = open_or_create(self.model.backbone, dataset_meta, cameras, config)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        if self.tower_cache is not None and "index" in batch:
            images = {cam: batch[cam] for cam in self.config.image_features}
            # The images' places take their cached tokens (ACT passes them to the backbone).
            batch = {**batch, **self.tower_cache.features(batch["index"], images, self.model.backbone.tokens)}
        return super().forward(batch)
