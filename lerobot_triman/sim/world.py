"""The simulated scene behind `--robot.backend=sim`: Piper arms on CAN channels, and their cameras.

The arms live in a simulator process of their own (`lerobot_triman.sim.server`), reached over python-can
interface `triman_sim`; `SimWorld` starts it, names the channels, renders cameras from the world's state and
offers each simulated arm to tests (`world.arms["left"].stop_feedback()`, `.state`, ...). With `task` (one of
`sim.tasks.TASK_WORLDS`) the arms (`left`, `right`, `aux` as L, R, O) work in that task world: it steps at
`TASK_HZ` from the arms' poses while the simulator runs, and the wrist cameras show its parts
(`sim.wrist_camera`) instead of the arm alone; the robot keeps talking CAN to the same channels and reading the
same cameras.
"""

import contextlib
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from types import SimpleNamespace

import numpy as np

from .arm_view import render_arm_view
from .tasks import make_task_world
from .wrist_camera import render_wrist_camera

TINTS = {"left": (70, 110, 190), "right": (190, 110, 70), "aux": (80, 160, 90)}
START_TIMEOUT_S = 30.0
TASK_HZ = 100
TASK_ARMS = {"left": "L", "right": "R", "aux": "O"}


class SimArm:
    """A handle on one simulated arm in the simulator process (fault injection and state, for tests)."""

    def __init__(self, world: "SimWorld", name: str):
        self.world, self.name = world, name

    def _set(self, field: str, value) -> None:
        self.world.request({"op": "set", "arm": self.name, "field": field, "value": value})

    def stop_feedback(self) -> None:
        self._set("feedback", False)

    def resume_feedback(self) -> None:
        self._set("feedback", True)

    def refuse_enable(self, refuse: bool = True) -> None:
        self._set("refuse_enable", refuse)

    def refuse_disable(self, refuse: bool = True) -> None:
        self._set("refuse_disable", refuse)

    def set_error(self, bits: int) -> None:
        """Joint communication fault bits (0-5) of the status frame's error word."""
        self._set("error_bits", bits)

    def set_arm_status(self, code: int) -> None:
        """The status frame's arm status (0x01 e-stop, 0x07 collision, ...)."""
        self._set("arm_status", code)

    def set_teach_status(self, code: int) -> None:
        """The status frame's teach status (0x01 teach recording, 0x03 executing a taught trajectory, ...)."""
        self._set("teach_status", code)

    def set_collision_levels(self, levels) -> None:
        """Collision protection level per joint, 0 (detection off) .. 8."""
        self._set("collision_levels", list(levels))

    def send(self, arbitration_id: int, data: bytes) -> None:
        """Hand the arm a frame directly, as a pendant or another controller would (the nodes on its bus do not see
        it)."""
        self.world.request({"op": "receive", "arm": self.name, "id": arbitration_id, "data": list(data)})

    def emergency_stop(self) -> None:
        """MotionCtrl_1(0x01): the arm's emergency stop."""
        self.send(0x150, bytes([0x01, 0, 0, 0, 0, 0, 0, 0]))

    def power_cycle(self) -> None:
        """The arm's power switch off and on (it drops onto its stops, then boots disabled, in standby)."""
        self.world.request({"op": "power_cycle", "arm": self.name})

    def set_ctrl_mode(self, mode: int) -> None:
        """0x00 standby, 0x01 CAN control, 0x02 teaching (teach button), 0x06 linkage teaching (leader)."""
        self._set("ctrl_mode", mode)

    def set_teaching_mode(self, on: bool = True) -> None:
        self.set_ctrl_mode(0x06 if on else 0x00)

    def set_driver_fault(self, motor: int, bits: int) -> None:
        """Status bits of motor 1..6's driver (1 motor over-temperature, 2 over-current, 4 collision, 7 stall)."""
        faults = list(self.state.driver_faults)
        faults[motor - 1] = bits
        self._set("driver_faults", faults)

    def set_gripper_fault(self, bits: int) -> None:
        self._set("gripper_faults", bits)

    def silence(self, *arbitration_ids: int) -> None:
        """Stop sending these frames (none: send all again)."""
        self._set("silent_frames", list(arbitration_ids))

    def block_gripper(self, opening_mm: float | None) -> None:
        """An object in the hand: closing, the fingers stop at this opening (None: nothing held)."""
        self._set("gripper_block_mm", opening_mm)

    def hand_guide(self, joints_deg, gripper_mm: float) -> None:
        """Move the arm by hand, as an operator moves a leader (or a disabled arm)."""
        self.world.request(
            {"op": "hand_guide", "arm": self.name, "joints_deg": list(map(float, joints_deg)), "gripper_mm": gripper_mm}
        )

    @property
    def state(self) -> SimpleNamespace:
        """The arm's state now: joints_deg, gripper_mm, enabled (every joint motor), motors_enabled, ctrl_mode,
        move_mode, arm_status, falls, power_cuts, received, ..."""
        fields = self.world.request({"op": "state", "arm": self.name})
        fields["received"] = {int(k): v for k, v in fields["received"].items()}
        fields["joints_deg"] = np.asarray(fields["joints_deg"])
        return SimpleNamespace(**fields)

    def snapshot(self) -> tuple[np.ndarray, float]:
        pose = self.world.snapshot()[self.name]
        return pose[:6], float(pose[6])

    def received(self, arbitration_id: int) -> int:
        """How many frames with this id the arm has received."""
        return self.state.received.get(arbitration_id, 0)


class SimWorld:
    """One simulated Piper per arm name, in one simulator process.

    `arm` holds `SimulatedPiper` options (boot_pose, boot_enabled, firmware, boot_target, ...) for every arm,
    `per_arm` those of one arm by name (`{"left": {"firmware": "S-V1.5-1"}}`); `teaching` names arms that boot
    as leaders (MasterSlaveConfig(0xFA): control frames only); `trace` is a .npz path where the simulator saves,
    when it stops, each arm's own trajectory (`arm_<name>`: rows of wall time, J1..J6 deg, gripper mm, enabled)
    and the events marked with `mark` (e.g. when the robot engaged an arm). `task`: the task world the arms work
    in (see the module; its arms must be `left`, `right` and `aux`), read with `task_world()`."""

    bustype = "triman_sim"  # the python-can interface that reaches the simulated arms' channels

    def __init__(
        self,
        arm_names,
        *,
        arm: dict | None = None,
        per_arm: dict | None = None,
        teaching=(),
        trace: str | None = None,
        task: str | None = None,
    ):
        self.names = tuple(arm_names)
        if task is not None and set(self.names) != set(TASK_ARMS):
            raise ValueError(f"a task world needs the arms {sorted(TASK_ARMS)}, got {sorted(self.names)}")
        self.task = make_task_world(task) if task is not None else None
        self._task_lock = threading.Lock()
        self._stepper: threading.Thread | None = None
        self.config = {
            "arms": list(self.names),
            "arm": arm or {},
            "per_arm": per_arm or {},
            "teaching": list(teaching),
            "trace": trace,
        }
        self.arms = {name: SimArm(self, name) for name in self.names}
        self.folder: str | None = None
        self._process: subprocess.Popen | None = None
        self._control: socket.socket | None = None
        self._lock = threading.Lock()

    def channel(self, arm: str) -> str:
        return os.path.join(self.folder, f"{arm}.can")

    def start(self) -> "SimWorld":
        self.folder = tempfile.mkdtemp(prefix="triman-sim-")
        log = os.path.join(self.folder, "simulator.log")
        with open(log, "wb") as stderr:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "lerobot_triman.sim.server", self.folder, json.dumps(self.config)],
                stdin=subprocess.DEVNULL,
                stderr=stderr,
            )
        deadline = time.monotonic() + START_TIMEOUT_S
        while self._control is None:
            if self._process.poll() is not None or time.monotonic() > deadline:
                with open(log, errors="replace") as f:
                    error = f.read()
                self.stop()
                raise RuntimeError(f"the Piper simulator did not start: {error[-2000:]}")
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            try:
                sock.connect(os.path.join(self.folder, "control"))
                self._control = sock
            except OSError:
                sock.close()
                time.sleep(0.02)
        if self.task is not None:
            self.task.reset()
            self._stepper = threading.Thread(target=self._step_task, name="triman-sim-task", daemon=True)
            self._stepper.start()
        return self

    def _step_task(self) -> None:
        """Step the task world from the arms' poses at `TASK_HZ` until the simulator stops."""
        last = time.monotonic()
        while self._control is not None:
            try:
                poses = self.snapshot()
            except (RuntimeError, OSError, ValueError):  # stopping
                return
            now = time.monotonic()
            with self._task_lock:
                self.task.step({TASK_ARMS[name]: np.asarray(pose) for name, pose in poses.items()}, now - last)
            last = now
            time.sleep(1 / TASK_HZ)

    @contextlib.contextmanager
    def task_world(self):
        """The task world, held still while in use: `with world.task_world() as task: task.success`."""
        with self._task_lock:
            yield self.task

    def request(self, message: dict):
        with self._lock:
            if self._control is None:
                raise RuntimeError("the Piper simulator is not running")
            self._control.send(json.dumps(message).encode())
            reply = json.loads(self._control.recv(1 << 20))
        if isinstance(reply, dict) and "error" in reply:
            raise ValueError(reply["error"])
        return reply

    def snapshot(self) -> dict[str, list[float]]:
        """Every arm's pose now: J1..J6 (deg) and the gripper opening (mm)."""
        return self.request({"op": "snapshot"})

    def mark(self, arm: str, event: str) -> None:
        """Record an event (e.g. "engaged") in the simulator's trace."""
        self.request({"op": "mark", "arm": arm, "event": event})

    def stop(self) -> None:
        """Stop the simulator (it saves its trace first) and remove its sockets."""
        stepper, self._stepper = self._stepper, None
        if self._control is not None:
            with contextlib.suppress(OSError, ValueError):  # it may have gone already
                self.request({"op": "stop"})
            self._control.close()
            self._control = None
        if stepper is not None:
            stepper.join(timeout=5)
        if self._process is not None:
            try:
                self._process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
            self._process = None
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)
            self.folder = None

    def render(self, arm: str, height: int, width: int) -> np.ndarray:
        """The arm's wrist-camera view (H, W, 3 uint8 RGB) of the current state."""
        if self.task is not None:
            with self._task_lock:
                return render_wrist_camera(self.task, TASK_ARMS[arm], height, width, TINTS.get(arm, (120, 120, 120)))
        pose = self.snapshot()[arm]
        return render_arm_view(pose[:6], pose[6], height, width, TINTS.get(arm, (120, 120, 120)))
