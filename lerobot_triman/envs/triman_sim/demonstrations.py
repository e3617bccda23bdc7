"""Scripted demonstrations in the simulated suite: the scripted operator at the controls, in simulated time.

`ScriptedDriver` is the operator of `triman_pairwise` (its task scripts, timing noise and ground truth) working
two arms at a time through the same pairwise switch and engagement gate, its commands going straight into
`TriManSimEnv` instead of through the record loop: an episode takes milliseconds of wall clock per second.
`record_demonstrations` writes N episodes with LeRobot's writer (`LeRobotDataset.create` / `add_frame` /
`save_episode`), the active pair per frame (`teleop.mode`, as `lerobot-triman-record`) and the annotation
sidecar with fingerprints, so `lerobot-dats` retimes it as it is.
"""

import logging
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_triman.piper_spec import FEATURES
from lerobot_triman.processors.dats.source import append_sidecar_line
from lerobot_triman.sim.tasks import ARMS, TASK_WORLDS
from lerobot_triman.teleoperators.triman_pairwise.config_triman_pairwise import TriManPairwiseConfig
from lerobot_triman.teleoperators.triman_pairwise.scripted import KIND, STYLES, OperatorStyle, ScriptedOperator
from lerobot_triman.teleoperators.triman_pairwise.switching import MODE_FEATURE, MODE_INDEX, MODE_SPEC, PairwiseSwitch

from .triman_sim_env import ACTION_NAMES, CAMERAS, TriManSimEnv

logger = logging.getLogger(__name__)
VIDEO_AXES = ["height", "width", "channels"]


class ScriptedDriver:
    """One scripted episode's actions, tick by tick. `script` replaces the task's segments (see
    `ScriptedOperator`; else the driver performs the episode's own, `TriManSimEnv.script`); `config` gives the
    pairwise switch's settings (default: `triman_pairwise`'s, its slew limit per tick scaled from 50 Hz to `fps`);
    `style`: how the operator works the leaders (`OperatorStyle`)."""

    def __init__(
        self,
        task: str,
        fps: int,
        seed: int,
        *,
        script=None,
        config: TriManPairwiseConfig | None = None,
        style: OperatorStyle = KIND,
    ):
        default = TriManPairwiseConfig(leader="scripted", script=task, fps=fps, keyboard="none")
        default.max_step_deg, default.max_step_mm = default.max_step_deg * 50 / fps, default.max_step_mm * 50 / fps
        self.config = config or default
        self.mapping = {mode: tuple(arms) for mode, arms in self.config.mapping.items()}
        self.own_script = script is not None
        self.operator = ScriptedOperator(task, fps, mapping=self.mapping, seed=seed, script=script, style=style)

    def begin(self, agent_pos: np.ndarray, script=None) -> None:
        """Start the episode from the arms' present pose (21 values) and, unless the driver has its own script, on
        the episode's `script` (its object layout)."""
        if script is not None and not self.own_script:
            self.operator.script = tuple(script)
        present = np.asarray(agent_pos, dtype=np.float64).reshape(3, 7)
        held = {arm: dict(zip(FEATURES, row.tolist(), strict=True)) for arm, row in zip(ARMS, present, strict=True)}
        self.switch = PairwiseSwitch(
            held,
            self.config.engage_limits(),
            mapping=self.mapping,
            mode=self.operator.first_mode,
            engage=self.config.engage,
        )
        self.operator.begin_episode(0)

    def act(self) -> np.ndarray:
        """The next action (21 targets): the operator's mode and leaders through the pairwise switch."""
        mode, leaders = self.operator.step(self.switch.held(), engaged=True)
        self.switch.request(mode)
        commands = self.switch.step(leaders)
        return np.array([commands[arm][k] for arm in ARMS for k in FEATURES], dtype=np.float32)

    @property
    def mode_index(self) -> int:
        return MODE_INDEX[self.switch.mode]

    @property
    def done(self) -> bool:
        """The script's motions are over and the arms had time to come to rest (`ScriptedOperator.over`)."""
        return self.operator.over


def run_episode(env: TriManSimEnv, driver: ScriptedDriver, seed: int) -> dict:
    """One scripted episode: `states`, `actions`, `modes` (per frame, the observation before its action),
    `environment_states` and `images` (None without), `success` at the end and `steps_to_success` (-1: never)."""
    obs, _ = env.reset(seed=seed)
    driver.begin(obs["agent_pos"], env.script)
    rows = {"states": [], "actions": [], "modes": [], "environment_states": [], "images": []}
    info = {"is_success": False, "steps_to_success": -1}
    while not driver.done and len(rows["actions"]) < env._max_episode_steps:
        action = driver.act()
        rows["states"].append(obs["agent_pos"])
        rows["environment_states"].append(obs.get("environment_state"))
        rows["images"].append(obs.get("pixels"))
        rows["actions"].append(action)
        rows["modes"].append(driver.mode_index)
        obs, _, _, _, info = env.step(action)
    return {**rows, "success": bool(info["is_success"]), "steps_to_success": int(info["steps_to_success"])}


def record_demonstrations(
    task: str,
    num_episodes: int,
    repo_id: str,
    root: str | Path,
    *,
    seed: int = 0,
    fps: int = 50,
    obs_type: str = "agent_pos",
    style: str = "kind",
    staging: str = "task",
    env_options: dict | None = None,
) -> tuple[LeRobotDataset, list[dict]]:
    """Write `num_episodes` scripted demonstrations of `task` (episode i seeded `seed + i`) into a new
    LeRobotDataset at `root`, the operator working in `style` (`STYLES`) on the task's script in `staging` ("task"
    or "paper", the world laid out for it) and the env made with
    `env_options` (its variation: `TriManSimEnv`), observed as `TriManSimEnv` with `obs_type` observes: other
    than `agent_pos`, also
    `observation.environment_state` (the world's object state belongs to no arm, so `lerobot-dats` then needs
    `--drop-features observation.environment_state`; the arms' wrist views are retimed with their arms), or the
    wrist cameras `observation.images.{left,right,aux}_wrist` (video; each retimed with its arm).
    Returns the dataset (finalised) and per episode its length, `success` and `steps_to_success`."""
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be at least 1, got {num_episodes}")
    if style not in STYLES:
        raise ValueError(f"style must be one of {', '.join(STYLES)}, got {style!r}")
    longest = round(4 * TASK_WORLDS[task].episode_s * STYLES[style].time_scale * fps)  # a script that never ends
    options = {"render_mode": None, "terminate_on_success": False, "max_episode_steps": longest, **(env_options or {})}
    env = TriManSimEnv(task, fps, obs_type=obs_type, staging=staging, **options)
    vector = {"dtype": "float32", "shape": (21,), "names": list(ACTION_NAMES)}
    features = {"observation.state": vector, "action": vector, MODE_FEATURE: MODE_SPEC}
    environment_state, cameras = bool(env.state_names), "pixels" in env.observation_space.spaces
    if environment_state:
        names = list(env.state_names)
        features["observation.environment_state"] = {"dtype": "float32", "shape": (len(names),), "names": names}
    for camera in CAMERAS if cameras else ():
        shape = (*env.render_size, 3)
        features[f"observation.images.{camera}"] = {"dtype": "video", "shape": shape, "names": VIDEO_AXES}
    dataset = LeRobotDataset.create(repo_id, fps, features, root=root, robot_type="triman_piper", use_videos=cameras)
    summary = []
    for index in range(num_episodes):
        driver = ScriptedDriver(task, fps, seed + index, style=STYLES[style])
        episode = run_episode(env, driver, seed + index)
        if not episode["success"]:
            logger.warning("scripted demonstration %d of '%s' (seed %d) did not succeed", index, task, seed + index)
        for k, action in enumerate(episode["actions"]):
            frame = {
                "observation.state": episode["states"][k],
                "action": action,
                MODE_FEATURE: np.array([episode["modes"][k]], dtype=np.int64),
                "task": env.task_description,
            }
            if environment_state:
                frame["observation.environment_state"] = episode["environment_states"][k]
            for camera in CAMERAS if cameras else ():
                frame[f"observation.images.{camera}"] = episode["images"][k][camera]
            dataset.add_frame(frame)
        dataset.save_episode()
        append_sidecar_line(dataset.root, driver.operator.annotation(index), np.stack(episode["actions"]))
        summary.append({k: episode[k] for k in ("success", "steps_to_success")} | {"length": len(episode["actions"])})
    dataset.finalize()
    return dataset, summary
