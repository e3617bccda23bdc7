"""`triman_piper`: three AgileX Piper arms as one LeRobot robot, composed like LeRobot's bimanual robots.

Features: `left_joint_1.pos` ... `left_gripper.pos`, the same for `right_` and `aux_` (21 values), and one camera
per configured camera, `left_wrist` etc. Units: degrees and millimetres.
"""

import logging
import time
from functools import cached_property

from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots.robot import Robot
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from lerobot_triman.piper_spec import FEATURES
from lerobot_triman.sim.camera import SimArmCamera, SimArmCameraConfig

from ..piper_arm.approach import ApproachSettings
from ..piper_arm.piper_arm import MotionSettings, PiperArm, PiperArmError
from .config_triman_piper import TriManPiperConfig

logger = logging.getLogger(__name__)

_CONNECTED: list["TriManPiper"] = []  # connected robots of this process, newest last


def connected_robot() -> "TriManPiper | None":
    """The most recently connected `triman_piper` of this process, if any: a teleoperator in the same process
    (stock lerobot-record, lerobot-teleoperate) starts from its present pose instead of a built-in one."""
    return _CONNECTED[-1] if _CONNECTED else None


class TriManPiper(Robot):
    """Three Piper followers. Every command is clamped, step-capped and filled from the last command (never zero)."""

    config_class = TriManPiperConfig
    name = "triman_piper"

    def __init__(self, config: TriManPiperConfig):
        super().__init__(config)
        self.config = config
        approach = ApproachSettings(
            speed_deg_s=config.approach_speed_deg_s,
            speed_mm_s=config.approach_speed_mm_s,
            tolerance_deg=config.engage_tolerance_deg,
            tolerance_mm=config.engage_tolerance_mm,
            pause_s=config.command_pause_s,
        )
        motion = MotionSettings(
            speed_percent=config.speed_percent,
            approach=approach,
            max_relative_target=config.max_relative_target,
            feedback_timeout_s=config.feedback_timeout_s,
            driver_timeout_s=config.driver_timeout_s,
            enable_timeout_s=config.enable_timeout_s,
            rest_timeout_s=config.rest_timeout_s,
            gripper_effort=config.gripper_effort,
        )
        self.world = None
        if config.backend == "sim":
            from lerobot_triman.sim.tasks import HOME
            from lerobot_triman.sim.world import SimWorld

            boot_pose = config.sim_boot_pose or (HOME.tolist() if config.sim_task else None)
            boot = {"boot_pose": boot_pose} if boot_pose else {}
            self.world = SimWorld(config.arms, arm=boot, trace=config.sim_trace, task=config.sim_task)
        self.arms = {
            prefix: PiperArm(
                prefix,
                arm,
                motion,
                bustype=self.world.bustype if self.world else "socketcan",
                channel=arm.can_interface,
            )
            for prefix, arm in config.arms.items()
        }
        self.cameras = dict(make_cameras_from_configs(config.cameras))
        for prefix, arm in config.arms.items():
            cams = dict(arm.cameras) or ({"wrist": SimArmCameraConfig()} if self.world else {})
            for key, cam in cams.items():
                if isinstance(cam, SimArmCameraConfig):
                    if self.world is None:
                        raise ValueError(f"{prefix}_{key}: camera type triman_sim needs --robot.backend=sim")
                    self.cameras[f"{prefix}_{key}"] = SimArmCamera(cam, self.world, prefix)
                else:
                    self.cameras[f"{prefix}_{key}"] = make_cameras_from_configs({key: cam})[key]

    @cached_property
    def _motors_ft(self) -> dict[str, type]:
        return {f"{prefix}_{key}": float for prefix in self.arms for key in FEATURES}

    @cached_property
    def _cameras_ft(self) -> dict[str, tuple]:
        return {key: (cam.height, cam.width, 3) for key, cam in self.cameras.items()}

    @cached_property
    def observation_features(self) -> dict[str, type | tuple]:
        return {**self._motors_ft, **self._cameras_ft}

    @cached_property
    def action_features(self) -> dict[str, type]:
        return self._motors_ft

    @property
    def is_connected(self) -> bool:
        return all(arm.is_connected for arm in self.arms.values()) and all(
            cam.is_connected for cam in self.cameras.values()
        )

    @property
    def is_calibrated(self) -> bool:
        return True  # Piper joints are calibrated at the factory; there is nothing to store

    def calibrate(self) -> None:
        logger.info("triman_piper: Piper arms need no calibration")

    def configure(self) -> None:
        pass

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        if self.world is not None:
            self.world.start()
            for prefix, arm in self.arms.items():
                arm.channel = self.world.channel(prefix)
                arm.on_engaged = lambda name: self.world.mark(name, "engaged")
        opened, enabled = [], []
        try:
            for arm in self.arms.values():  # all buses first: each arm is listened to while the others open
                arm.open()
                opened.append(arm)
            for arm in self.arms.values():  # no arm is enabled before every arm and camera passed its checks
                arm.prepare()
            for cam in self.cameras.values():
                cam.connect()
            for arm in self.arms.values():
                arm.enable()
                enabled.append(arm.name)
        except BaseException as failed:
            for arm in opened:
                arm.close()
            if self.world is not None:
                self.world.stop()
            if enabled and isinstance(failed, PiperArmError):
                raise PiperArmError(
                    f"{failed}; arms {', '.join(enabled)} were enabled before and hold where they stand: support "
                    "them before switching them off"
                ) from failed
            raise
        _CONNECTED.append(self)

    def present_pose(self) -> dict[str, float]:
        """Every arm's present joints (deg) and gripper opening (mm), with the robot's feature names."""
        return {f"{prefix}_{key}": value for prefix, arm in self.arms.items() for key, value in arm.read().items()}

    @property
    def engaged(self) -> dict[str, bool]:
        """Per arm prefix: True once the arm follows commands normally (after its slow first approach)."""
        return {prefix: arm.engaged for prefix, arm in self.arms.items()}

    @check_if_not_connected
    def get_observation(self) -> dict:
        obs = self.present_pose()
        for key, cam in self.cameras.items():
            obs[key] = cam.async_read()
        return obs

    @check_if_not_connected
    def send_action(self, action: dict) -> dict:
        """Send what the action gives for each arm (missing entries hold); returns the commands actually sent."""
        sent = {}
        for prefix, arm in self.arms.items():
            own = {key.removeprefix(f"{prefix}_"): v for key, v in action.items() if key.startswith(f"{prefix}_")}
            sent.update({f"{prefix}_{key}": value for key, value in arm.write(own).items()})
        return sent

    @check_if_not_connected
    def disconnect(self) -> None:
        """Disconnect every arm (`disconnect_mode`) and camera. With `rest` all arms fold together, then (all
        folded) sweep to rest, and are disabled once they got there; an arm's fault on the way stops all three
        where they are (enabled, holding), and every failure is raised together at the end."""
        if self in _CONNECTED:
            _CONNECTED.remove(self)
        problems = []
        if self.config.disconnect_mode == "rest":
            problems = self._rest_all()
        for arm in self.arms.values():
            arm.close()
        for cam in self.cameras.values():
            cam.disconnect()
        if self.world is not None:
            self.world.stop()
        if problems:
            raise PiperArmError("; ".join(problems))

    def _rest_all(self) -> list[str]:
        """Move every arm to rest; returns the problems. No arm moves on its own next to a faulted one."""
        reached = dict.fromkeys(self.arms, False)
        deadline = time.monotonic() + self.config.rest_timeout_s
        try:
            for arm in self.arms.values():
                arm.begin_rest()
            while time.monotonic() < deadline and not all(reached.values()):
                folded = all(arm.folded for arm in self.arms.values())  # no arm sweeps beside an unfolded one
                for name in [n for n, done in reached.items() if not done]:
                    reached[name] = self.arms[name].rest_step(sweep=folded)
                time.sleep(0.02)
        except PiperArmError as fault:
            return [str(fault), self._hold_all_but(fault)]
        problems = []
        for name, arm in self.arms.items():
            try:
                arm.finish_rest(reached[name])
            except PiperArmError as exc:
                problems.append(str(exc))
        for problem in problems:
            logger.error("%s", problem)
        return problems

    def _hold_all_but(self, fault: PiperArmError) -> str:
        """After an arm's fault on the way to rest: every other arm holds where it is, enabled."""
        held, lost = [], []
        for name, arm in self.arms.items():
            if str(fault).startswith(f"arm {name}:"):
                continue
            try:
                arm.hold()
                held.append(name)
            except Exception as exc:  # a second arm's bus failing must not hide the first fault
                lost.append(f"{name} ({exc})")
        message = (
            f"arms {', '.join(held) or 'none'} stopped where they were and stay enabled, holding, since an arm "
            "faulted on the way to rest. Fix: clear the fault, then move the arms to rest (reconnect and "
            "disconnect with --robot.disconnect_mode=rest) or support them before powering off"
        )
        if lost:
            message += f"; could not command {', '.join(lost)}"
        logger.error("%s; %s", fault, message)
        return message
