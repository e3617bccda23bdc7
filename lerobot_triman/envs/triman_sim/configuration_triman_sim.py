"""`--env.type=triman_sim`: the simulated tri-arm task suite, for `lerobot-eval` and `lerobot-train`."""

from dataclasses import dataclass, field
from functools import partial

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import freeze_after_episode_end
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_triman.sim.choices import OBS_TYPES, STAGINGS, VARIATION
from lerobot_triman.sim.tasks import TASK_WORLDS, make_task_world

from .policy_fit import check_policy_fits
from .triman_sim_env import CAMERAS, TriManSimEnv, environment_state_names


@EnvConfig.register_subclass("triman_sim")
@dataclass
class TriManSimEnvConfig(EnvConfig):
    """`task`: one of `sim.tasks.TASK_WORLDS`, laid out for its script or (`staging="paper"`) the paper's staging.
    `episode_length` in control steps (None: the task's default, as `TriManSimEnv` sets it). Actions and
    `observation.state` are `triman_piper`'s 21 values (deg, mm);
    `observation.environment_state` the task world's state (`obs_type=environment_state_agent_pos`, no arm's) or
    every arm's wrist view (`obs_type=wrist_view_agent_pos`, the default, owned by the arms: `lerobot-dats`
    retimes it);
    `observation.images.{left,right,aux}_wrist` the arms' wrist cameras (`obs_type=wrist_cameras_agent_pos`,
    `render_size` pixels). Variation (`start_noise_deg`, `object_jitter_m`, `state_noise`, `view_noise_m`) and
    the failure rule (`stall_s`: no progress for that long ends a trial) as `TriManSimEnv` documents them."""

    task: str | None = "lid_eraser"
    fps: int = 50
    episode_length: int | None = None
    obs_type: str = "wrist_view_agent_pos"  # as lerobot-triman-sim-demos records by default
    speed_percent: int = 60
    start_noise_deg: float = 1.0
    object_jitter_m: float = 0.0
    state_noise: float = 0.0
    view_noise_m: float = 0.0
    stall_s: float | None = None
    staging: str = "task"  # "paper": the world laid out for the paper's staging (as lerobot-triman-sim-demos --staging)
    render_mode: str = "rgb_array"
    render_size: tuple[int, int] = (96, 128)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE, "environment_state": OBS_ENV_STATE}
    )

    def __post_init__(self):
        if self.task not in TASK_WORLDS:
            raise ValueError(f"--env.task must be one of {', '.join(TASK_WORLDS)}; got {self.task!r}")
        if self.staging not in STAGINGS:
            raise ValueError(f"--env.staging must be one of {', '.join(STAGINGS)}; got {self.staging!r}")
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"--env.obs_type must be one of {', '.join(OBS_TYPES)}; got {self.obs_type!r}")
        if self.episode_length is not None and self.episode_length < 1:
            raise ValueError(f"--env.episode_length must be positive (or None); got {self.episode_length}")
        self.features[ACTION] = PolicyFeature(type=FeatureType.ACTION, shape=(21,))
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(21,))
        names = environment_state_names(make_task_world(self.task), self.obs_type)
        if names:
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(len(names),))
        if self.obs_type == "wrist_cameras_agent_pos":
            for camera in CAMERAS:
                shape = (*self.render_size, 3)
                self.features[f"pixels/{camera}"] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)
                self.features_map[f"pixels/{camera}"] = f"{OBS_IMAGES}.{camera}"

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "fps": self.fps,
            "max_episode_steps": self.episode_length,
            "obs_type": self.obs_type,
            "speed_percent": self.speed_percent,
            "stall_s": self.stall_s,
            "staging": self.staging,
            **{name: getattr(self, name) for name in VARIATION},
            "render_mode": self.render_mode,
            "render_size": tuple(self.render_size),
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """`{"triman_sim": {0: VectorEnv}}` of `n_envs` copies (the environment is not in gym's registry), once the
        policy `--policy.path` names is known to read only what they observe (`policy_fit`)."""
        check_policy_fits(self)
        make = freeze_after_episode_end(partial(TriManSimEnv, **self.gym_kwargs))  # a finished trial stops stepping
        same_step = gym.vector.AutoresetMode.SAME_STEP  # as LeRobot's own envs
        if use_async_envs and n_envs > 1:
            vector = gym.vector.AsyncVectorEnv([make] * n_envs, autoreset_mode=same_step, context="forkserver")
        else:
            vector = gym.vector.SyncVectorEnv([make] * n_envs, autoreset_mode=same_step)
        return {self.type: {0: vector}}
