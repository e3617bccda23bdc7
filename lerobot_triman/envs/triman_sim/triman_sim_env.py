"""`TriManSimEnv`: `triman_piper`'s three Piper arms in a task world, as a gymnasium environment.

Action: the 21 joint and gripper targets in `triman_piper`'s order (`left_joint_1.pos` ... `aux_gripper.pos`;
deg, mm), clamped to the Piper's limits like the robot does; a non-finite entry keeps that target. The arms
follow with the Piper simulator's dynamics (`sim.piper_model.slew_step`, 200 Hz inside each control step).
Observation: `agent_pos`, the 21 present values, and `environment_state` (named by `state_names`): with
`obs_type="environment_state_agent_pos"` the task world's state (object positions in m, flags in [0, 1]; it
belongs to no arm), with `obs_type="wrist_view_agent_pos"` every arm's wrist view (each part relative to the
arm's tip in m, and whether it grasps; see `sim.tasks.base`), entries named by arm so `lerobot-dats` retimes
them with it. With `obs_type="wrist_cameras_agent_pos"`, `pixels`: three wrist cameras (`left_wrist`,
`right_wrist`, `aux_wrist`; `render_size` uint8 RGB) drawn from the world (`sim.wrist_camera`), each its arm's.
Reward 1 on a step that ends in success, else 0; the episode terminates at success (unless
`terminate_on_success=False`, as for recording whole scripted demonstrations) and is truncated after
`max_episode_steps`, or (the paper's failure rule: unrecoverable for 10 s) once the task has made no progress for
`stall_s` seconds: nothing new in `TaskWorld.milestones` (a grasp, a release, an object landing somewhere, a
flag's new value) while no arm moved more than `STILL_DEG` (`STILL_MM` for a gripper) from where it stood. The
milestones alone are too coarse for it: the person-like demonstrations go up to 11 s between two of them.
`info`: `is_success`, `steps_to_success` (control steps from reset to the first success, -1 before), `stalled`
and the task's flags.

Variation, each drawn at `reset(seed=...)` (all off by default but the start pose): `start_noise_deg` (each
joint within that of `HOME`), `object_jitter_m` (each of the task's objects moved by up to that in x and y, the
scripted operator's motions with it: `sim.tasks.layout`; `script` is the episode's script as the operator
performs it, aimed at the objects from where the arms start), `state_noise`
(Gaussian noise on `agent_pos`, deg and mm, standard deviation) and `view_noise_m` (on the wrist view's part
offsets, m). `staging` lays the world out for the task's script ("task") or the paper's staging of it ("paper",
`triman_pairwise.task_scripts`); the default episode is the world's `episode_s` (`paper_episode_s` with "paper", at
the paper operator's pace).
"""

from functools import cached_property
from typing import ClassVar

import cv2
import gymnasium as gym
import numpy as np

from lerobot_triman.piper_spec import FEATURES
from lerobot_triman.sim.choices import OBS_TYPES
from lerobot_triman.sim.piper_model import slew_step
from lerobot_triman.sim.tasks import ARMS, HOME, make_task_world
from lerobot_triman.sim.tasks.base import HIGH, LOW
from lerobot_triman.sim.tasks.layout import aimed, draw_deltas, shifted_script
from lerobot_triman.sim.world import TINTS
from lerobot_triman.sim.wrist_camera import render_wrist_camera
from lerobot_triman.teleoperators.triman_pairwise.task_scripts import task_script
from lerobot_triman.teleoperators.triman_pairwise.triman_pairwise import PREFIX

ACTION_NAMES = tuple(f"{PREFIX[arm]}_{key}" for arm in ARMS for key in FEATURES)
CAMERAS = tuple(f"{PREFIX[arm]}_wrist" for arm in ARMS)  # `pixels` keys with wrist_cameras_agent_pos
PHYSICS_HZ = 200
MAX_SPEED_DEG_S = 180.0  # the Piper's (as `SimulatedPiper`)
GRIPPER_SPEED_MM_S = 100.0
TIME_CONSTANT_S = 0.04
STILL_DEG, STILL_MM = 1.0, 2.0  # an arm within these of where it stood has not moved (the stall rule)
VIEW_M = ((-0.1, 0.85), (-0.5, 0.5))  # x, y range of the top view


def environment_state_names(world, obs_type: str) -> tuple[str, ...]:
    """The names of `environment_state`'s entries for `obs_type` in `world`."""
    names = {"environment_state_agent_pos": "state_names", "wrist_view_agent_pos": "wrist_view_names"}
    return getattr(world, names[obs_type]) if obs_type in names else ()


class TriManSimEnv(gym.Env):
    """One task of the suite (variation and failure rule: module docstring); `speed_percent` of the Piper's joint
    speed, as `triman_piper`'s `speed_percent`."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str = "lid_eraser",
        fps: int = 50,
        max_episode_steps: int | None = None,
        obs_type: str = "environment_state_agent_pos",
        speed_percent: int = 60,
        start_noise_deg: float = 1.0,
        render_mode: str | None = "rgb_array",
        render_size: tuple[int, int] = (96, 128),
        terminate_on_success: bool = True,
        object_jitter_m: float = 0.0,
        state_noise: float = 0.0,
        view_noise_m: float = 0.0,
        stall_s: float | None = None,
        staging: str = "task",
    ):
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {', '.join(OBS_TYPES)}; got {obs_type!r}")
        if not (isinstance(fps, int) and fps > 0) or not 1 <= speed_percent <= 100 or start_noise_deg < 0:
            raise ValueError("fps must be a positive integer, speed_percent within 1..100, start_noise_deg >= 0")
        if min(object_jitter_m, state_noise, view_noise_m) < 0 or (stall_s is not None and stall_s <= 0):
            raise ValueError("object_jitter_m, state_noise and view_noise_m must be >= 0, stall_s positive or None")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None; got {render_mode!r}")
        self.world = make_task_world(task, staging)
        self.task, self.staging, self.task_description = task, staging, self.world.description
        self.fps, self.obs_type, self.render_mode, self.render_size = fps, obs_type, render_mode, tuple(render_size)
        default_s = self.world.paper_episode_s if staging == "paper" else self.world.episode_s
        self._max_episode_steps = max_episode_steps or round(default_s * fps)
        self.speed_deg_s = MAX_SPEED_DEG_S * speed_percent / 100
        self.start_noise_deg, self.terminate_on_success = start_noise_deg, terminate_on_success
        self.object_jitter_m, self.state_noise, self.view_noise_m = object_jitter_m, state_noise, view_noise_m
        self.stall_steps = None if stall_s is None else round(stall_s * fps)
        self.metadata = {**self.metadata, "render_fps": fps}
        low, high = np.tile(LOW, 3).astype(np.float32), np.tile(HIGH, 3).astype(np.float32)
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        spaces = {"agent_pos": gym.spaces.Box(low, high, dtype=np.float32)}
        if self.state_names:
            shape = (len(self.state_names),)
            spaces["environment_state"] = gym.spaces.Box(-np.inf, np.inf, shape, dtype=np.float32)
        if obs_type == "wrist_cameras_agent_pos":
            image = gym.spaces.Box(0, 255, (*self.render_size, 3), dtype=np.uint8)
            spaces["pixels"] = gym.spaces.Dict(dict.fromkeys(CAMERAS, image))
        self.observation_space = gym.spaces.Dict(spaces)
        self.reset()

    @cached_property
    def state_names(self) -> tuple[str, ...]:
        """The names of `environment_state`'s entries (empty with `obs_type="agent_pos"`)."""
        return environment_state_names(self.world, self.obs_type)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        noise = self.np_random.uniform(-1, 1, size=(3, 7)) * self.start_noise_deg
        noise[:, -1] = 0.0
        self.present = np.clip(HOME + noise, LOW, HIGH)  # (arm, J1..J6 deg + gripper mm), rows in ARMS order
        self.target = self.present.copy()
        script = None  # the task's nominal layout
        if self.object_jitter_m > 0:
            deltas = draw_deltas(self.world.objects, self.np_random, self.object_jitter_m)
            nominal = task_script(self.task, self.staging)
            script = shifted_script(nominal, self.world.objects, deltas, self.world.bases)
        self.world.reset(script)
        self.script = aimed(self.world.script, self.world.objects, self.world.bases, self._poses())
        self.world.step(self._poses(), 0.0)
        self.steps, self.steps_to_success, self.stalled = 0, -1, False
        self.reached, self.progress_step, self.stood = self.world.milestones(), 0, self.present.copy()
        return self._observation(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(3, 7)
        self.target = np.clip(np.where(np.isfinite(action), action, self.target), LOW, HIGH)
        substeps = max(1, round(PHYSICS_HZ / self.fps))
        dt = 1 / (self.fps * substeps)
        joints, gripper = self.present[:, :6], self.present[:, 6]  # views: updated in place
        for _ in range(substeps):
            joints += slew_step(joints, self.target[:, :6], dt, TIME_CONSTANT_S, self.speed_deg_s)
            gripper += slew_step(gripper, self.target[:, 6], dt, TIME_CONSTANT_S, GRIPPER_SPEED_MM_S)
        self.world.step(self._poses(), 1 / self.fps)
        self.steps += 1
        success = self.world.success
        if success and self.steps_to_success < 0:
            self.steps_to_success = self.steps
        new = self.world.milestones() - self.reached
        moved = np.abs(self.present - self.stood) > np.r_[np.full(6, STILL_DEG), STILL_MM]
        if new or moved.any():
            self.reached, self.progress_step, self.stood = self.reached | new, self.steps, self.present.copy()
        self.stalled = self.stall_steps is not None and self.steps - self.progress_step >= self.stall_steps
        truncated = not success and (self.steps >= self._max_episode_steps or self.stalled)
        terminated = success and self.terminate_on_success
        return self._observation(), float(success), terminated, truncated, self._info()

    def _poses(self) -> dict[str, np.ndarray]:
        return dict(zip(ARMS, self.present, strict=True))

    @cached_property
    def _view_offsets(self) -> np.ndarray:
        """Which wrist-view entries are part offsets (m), the ones `view_noise_m` applies to."""
        return np.array([name.endswith((".dx", ".dy", ".dz")) for name in self.world.wrist_view_names])

    def _observation(self) -> dict[str, np.ndarray]:
        state = self.present.reshape(-1)
        if self.state_noise > 0:
            state = state + self.np_random.normal(0, self.state_noise, state.shape)
        obs = {"agent_pos": state.astype(np.float32)}
        if self.obs_type == "environment_state_agent_pos":
            obs["environment_state"] = self.world.state()
        elif self.obs_type == "wrist_view_agent_pos":
            view = self.world.wrist_view()
            if self.view_noise_m > 0:
                view = view + self._view_offsets * self.np_random.normal(0, self.view_noise_m, view.shape)
            obs["environment_state"] = view.astype(np.float32)
        elif self.obs_type == "wrist_cameras_agent_pos":
            height, width = self.render_size
            obs["pixels"] = {
                f"{prefix}_wrist": render_wrist_camera(self.world, arm, height, width, TINTS[prefix])
                for arm, prefix in PREFIX.items()
            }
        return obs

    def _info(self) -> dict:
        return {
            "is_success": self.world.success,
            "steps_to_success": self.steps_to_success,
            "stalled": self.stalled,
            **self.world.flags,
        }

    def render(self) -> np.ndarray | None:
        """A top view of the table (H, W, 3 uint8 RGB) drawn from the world's state: each arm from its base to its
        tip in its tint, loose objects as squares (white while held)."""
        if self.render_mode is None:
            return None
        height, width = self.render_size
        image = np.full((height, width, 3), 48, np.uint8)
        (x0, x1), (y0, y1) = VIEW_M

        def pixel(point) -> tuple[int, int]:
            return int((point[1] - y0) / (y1 - y0) * width), int((x1 - point[0]) / (x1 - x0) * height)

        radius = max(2, height // 24)
        for arm, prefix in PREFIX.items():
            base = pixel(self.world.bases[arm][0])
            cv2.line(image, base, pixel(self.world.tips[arm]), TINTS[prefix], max(1, height // 48), cv2.LINE_AA)
            cv2.circle(image, pixel(self.world.tips[arm]), radius, TINTS[prefix], -1, cv2.LINE_AA)
        for obj in self.world.loose.values():
            u, v = pixel(obj.position)
            color = (255, 255, 255) if obj.held_by else (240, 200, 40)
            cv2.rectangle(image, (u - radius, v - radius), (u + radius, v + radius), color, -1)
        return image
