"""A zero-training reference for the closed-loop study: the nearest training frames' action chunks, replayed.

`KnnChunkPolicy` is memoryless: whenever its queue is empty it looks up the observation among a LeRobotDataset's
frames and queues the median chunk of the nearest ones. It runs in LeRobot's own `rollout`:

    policy = KnnChunkPolicy(dataset, chunk_size=100, n_action_steps=100)
    preprocessor, postprocessor = identity_processors()
    env_pre, env_post = make_env_pre_post_processors(env_cfg, None)
    rollout(vector_env, policy, env_pre, env_post, preprocessor, postprocessor, seeds=seeds)
"""

from collections import deque

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.processor.factory import make_policy_processor_pipelines
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn

STD_FLOOR = 1e-6
TIE_TOLERANCE = 1e-9


def identity_processors():
    """LeRobot's policy pre/post processor pair with no steps: observations and actions pass unchanged (the
    policy standardises its own inputs and returns actions in the dataset's units)."""
    return make_policy_processor_pipelines(input_steps=[], output_steps=[])


def read_frames(dataset: LeRobotDataset, keys: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`dataset`'s frames in episode and time order: observations (frames, dim), `keys` concatenated in the
    dataset's units; actions (frames, action_dim); episode_index (frames,)."""
    columns = dataset.hf_dataset.select_columns([*keys, ACTION, "episode_index", "frame_index"])
    frames = columns.with_format("numpy")[:]
    order = np.lexsort((frames["frame_index"], frames["episode_index"]))
    observations = np.concatenate([frames[key].reshape(len(order), -1) for key in keys], axis=1)
    return observations[order], frames[ACTION][order], frames["episode_index"][order]


def chunk_indices(episode_index: np.ndarray, chunk_size: int) -> np.ndarray:
    """(frames, chunk_size) frame indices of each frame's chunk t, t+1, ... within its episode, the episode's last
    frame repeated past its end. Frames are in episode and time order (`read_frames`)."""
    starts = np.flatnonzero(np.r_[True, episode_index[1:] != episode_index[:-1]])
    ends = np.r_[starts[1:], len(episode_index)]  # exclusive
    last = np.repeat(ends - 1, ends - starts)
    return np.minimum(np.arange(len(episode_index))[:, None] + np.arange(chunk_size), last[:, None])


class KnnChunkPolicy(nn.Module):
    """Nearest-neighbour action chunks from `dataset`'s frames, no training.

    A frame's observation is its `keys` (those the dataset has) concatenated and standardised per dimension by the
    dataset's mean and std (`meta.stats`; std floored at 1e-6); its chunk the `chunk_size` actions from it on in its
    episode, the last repeated past the episode's end. When a batch element's queue is empty, `select_action`
    takes the `k` nearest frames (Euclidean), and every further one tied with the k-th, and queues the first
    `n_action_steps` of their chunks' per-step, per-dimension median. Actions are in the dataset's units."""

    def __init__(
        self,
        dataset: LeRobotDataset,
        chunk_size: int,
        n_action_steps: int,
        k: int = 1,
        keys: tuple[str, ...] = (OBS_STATE, OBS_ENV_STATE),
    ):
        super().__init__()
        if not 1 <= n_action_steps <= chunk_size:
            raise ValueError(f"need 1 <= n_action_steps <= chunk_size, got {n_action_steps} and {chunk_size}")
        self.keys = tuple(key for key in keys if key in dataset.features)
        if not self.keys:
            raise ValueError(f"the dataset has none of the observation keys {keys}")
        observations, actions, episode_index = read_frames(dataset, self.keys)
        if not 1 <= k <= len(actions):
            raise ValueError(f"need 1 <= k <= {len(actions)} (the dataset's frames), got {k}")
        self.chunk_size, self.n_action_steps, self.k = chunk_size, n_action_steps, k
        stats = dataset.meta.stats
        mean, std = (np.concatenate([np.ravel(stats[key][stat]) for key in self.keys]) for stat in ("mean", "std"))
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float64))
        self.register_buffer("std", torch.as_tensor(np.maximum(std, STD_FLOOR), dtype=torch.float64))
        self.register_buffer("observations", self._standardise(torch.as_tensor(observations)))
        self.register_buffer("actions", torch.as_tensor(actions, dtype=torch.float32))
        self.register_buffer("chunks", torch.as_tensor(chunk_indices(episode_index, chunk_size)))
        self._queues: list[deque] | None = None

    def reset(self) -> None:
        """Clear every batch element's action queue (at the start of each rollout)."""
        self._queues = None

    def _standardise(self, vectors: Tensor) -> Tensor:
        """(B, dim) float64: `vectors` (B, dim), the keys concatenated, standardised by the dataset's stats."""
        return (vectors.to(self.mean) - self.mean) / self.std

    def neighbours(self, batch: dict[str, Tensor]) -> Tensor:
        """(B, frames) bool: per element of `batch` ((B, ...) tensors keyed like the dataset) its k nearest training
        frames and every further one tied with the k-th (|d - d_k| <= 1e-9 max(1, d_k))."""
        vectors = self._standardise(torch.cat([batch[key].flatten(1) for key in self.keys], dim=1))
        distances = torch.cdist(vectors, self.observations, compute_mode="donot_use_mm_for_euclid_dist")
        d_k = distances.kthvalue(self.k, dim=1, keepdim=True).values
        return distances <= d_k + TIE_TOLERANCE * d_k.clamp(min=1.0)

    def predict_chunk(self, batch: dict[str, Tensor]) -> Tensor:
        """(B, chunk_size, action_dim) float32: per element of `batch` the per-step, per-dimension median of its
        neighbours' chunks (of two middle values, their mean)."""
        return torch.stack([self.actions[self.chunks[mask]].quantile(0.5, dim=0) for mask in self.neighbours(batch)])

    def select_action(self, batch: dict[str, Tensor]) -> Tensor:
        """(B, action_dim) float32 on the policy's device: each element's next queued action, its queue refilled
        with the first n_action_steps of `predict_chunk` when empty."""
        size = len(batch[self.keys[0]])
        if self._queues is None:
            self._queues = [deque() for _ in range(size)]
        if len(self._queues) != size:
            raise ValueError(f"batch of {size}, but the queues hold {len(self._queues)}; call reset() first")
        empty = [i for i, queue in enumerate(self._queues) if not queue]
        if empty:
            chunks = self.predict_chunk({key: batch[key][empty] for key in self.keys})
            for i, chunk in zip(empty, chunks, strict=True):
                self._queues[i].extend(chunk[: self.n_action_steps])
        return torch.stack([queue.popleft() for queue in self._queues])
