"""One process of a multi-process launch making act_siglip2 with its tower cache, as lerobot-train does on every
process (`accelerate launch ... tower_cache_rank.py TOWER DATASET CACHE_DIR CONFIG_JSON`): prints its local rank,
the cache folder it opened and when (time.time()), as JSON after "OPENED "."""

import json
import os
import sys
import time

from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy

from lerobot_triman.policies.act_siglip2 import ACTSiglip2Config

if __name__ == "__main__":
    tower, root, cache_dir, kwargs = sys.argv[1:5]
    config = ACTSiglip2Config(
        siglip2_model=tower,
        cache_tower_features=True,
        tower_cache_dir=cache_dir,
        tower_cache_num_workers=0,
        **json.loads(kwargs),
    )
    policy = make_policy(config, ds_meta=LeRobotDatasetMetadata("local/raw", root=root))
    opened = {"local_rank": int(os.environ["LOCAL_RANK"]), "folder": str(policy.tower_cache.folder), "at": time.time()}
    print("OPENED " + json.dumps(opened), flush=True)
