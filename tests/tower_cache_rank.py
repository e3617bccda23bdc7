"""One process of a multi-process launch making act_siglip2 with its tower cache, as lerobot-train does on every
process (`accelerate launch ... tower_cache_rank.py TOWER DATASET CACHE_DIR CONFIG_JSON`), then a training step on
one frame of its own (frame 10 + local rank); prints its local rank, the cache folder it opened, when it began to
open it (time.time() as `TowerCache.open` was entered) and the frame, as JSON after "OPENED "."""

import json
import os
import sys
import time

from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors
from torch.utils.data import default_collate

from lerobot_triman.policies.act_siglip2 import ACTSiglip2Config
from lerobot_triman.policies.act_siglip2.tower_cache import TowerCache

OPENING: list[float] = []  # when each TowerCache.open of this process began


def record_opening(open_cache):
    def opening(cls, folder, reference):
        OPENING.append(time.time())
        return open_cache(cls, folder, reference)

    return classmethod(opening)


if __name__ == "__main__":
    TowerCache.open = record_opening(TowerCache.open.__func__)
    tower, root, cache_dir, kwargs = sys.argv[1:5]
    config = ACTSiglip2Config(
        siglip2_model=tower,
        cache_tower_features=True,
        tower_cache_dir=cache_dir,
        **json.loads(kwargs),
    )
    meta = LeRobotDatasetMetadata("local/raw", root=root)
    rank = int(os.environ["LOCAL_RANK"])
    time.sleep(3.0 if rank == 0 else 0.0)  # the first process comes late: the other finds no cache and waits
    policy = make_policy(config, ds_meta=meta)
    assert len(OPENING) == 1, OPENING
    opened = {"local_rank": rank, "folder": str(policy.tower_cache.folder), "at": OPENING[0], "frame": 10 + rank}
    delta = {"action": [i / meta.fps for i in range(policy.config.chunk_size)]}
    dataset = LeRobotDataset("local/raw", root=root, delta_timestamps=delta, video_backend="pyav")
    preprocessor, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    policy.train()
    policy.forward(preprocessor(default_collate([dataset[opened["frame"]]])))
    print("OPENED " + json.dumps(opened), flush=True)
