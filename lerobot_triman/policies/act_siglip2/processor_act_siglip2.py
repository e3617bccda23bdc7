"""Pre- and post-processing of `act_siglip2`: exactly ACT's (images stay in [0, 1]: the tower normalises)."""

from lerobot.policies.act.processor_act import make_act_pre_post_processors

from .configuration_act_siglip2 import ACTSiglip2Config


def make_act_siglip2_pre_post_processors(config: ACTSiglip2Config, dataset_stats=None):
    return make_act_pre_post_processors(config, dataset_stats=dataset_stats)
