"""One process of a multi-process launch making act_siglip2 with its tower cache, as lerobot-train does on every
process (`accelerate launch ... tower_cache_rank.py TOWER DATASET CACHE_DIR CONFIG_JSON`), then a training step on
one frame of its own (frame 10 + local rank); prints its local rank, the cache folder it opened and when
(time.time()), and the frame, as JSON after "OPENED "."""

import json
import os
import sys
import time

from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors
from torch.utils.data import default_collate

from lerobot_triman.policies.act_siglip2 import ACTSiglip2Config

if __name__ == "__main__":
    tower, root, cache_dir, kwargs = sys.argv[1:5]
    config = ACTSiglip2Config(
        siglip2_model=tower,
        cache_tower_features=True,
        tower_cache_dir=cache_dir,
        **json.loads(kwargs),
    )
    meta = LeRobotDatasetMetadata("local/raw", root=root)
    policy = make_policy(config, ds_meta=meta)
    rank = int(os.environ["LOCAL_RANK"])
    opened = {"local_rank": rank, "folder": str(policy.tower_cache.folder), "at": time.time(), "frame": 10 + rank}
    delta = {"action": [i / meta.fps for i in range(policy.config.chunk_size)]}
    dataset = LeRobotDataset("local/raw", root=root, delta_timestamps=delta, video_backend="pyav")
    preprocessor, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    policy.train()
    policy.forward(preprocessor(default_collate([dataset[opened["frame"]]])))
    print("OPENED " + json.dumps(opened), flush=True)
