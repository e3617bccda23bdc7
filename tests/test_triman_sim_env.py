"""`triman_sim` as LeRobot sees it: gymnasium's checker, the EnvConfig registry, stock `lerobot-eval` refusing a
policy trained on other observations (tests/test_docs_sim_flow.py runs it on a trained one), and scripted
demonstrations that load in LeRobotDataset and pass `lerobot-dats --dry-run`."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from lerobot.datasets.language import LANGUAGE_COLUMNS
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env, make_env_config

from lerobot_triman.envs.triman_sim import ACTION_NAMES, TriManSimEnv, TriManSimEnvConfig
from lerobot_triman.envs.triman_sim.demonstrations import ScriptedDriver, record_demonstrations, run_episode
from lerobot_triman.envs.triman_sim.policy_fit import observation_mismatches
from lerobot_triman.envs.triman_sim.triman_sim_env import CAMERAS
from lerobot_triman.piper_spec import LIMITS
from lerobot_triman.processors.dats.source import SIDECAR_RELPATH
from lerobot_triman.scripts.lerobot_dats import main as lerobot_dats
from lerobot_triman.scripts.lerobot_triman_sim_demos import main as sim_demos
from lerobot_triman.sim.tasks import TASK_WORLDS
from lerobot_triman.teleoperators.triman_pairwise.scripted import STYLES

from .conftest import STATE_NAMES, save_untrained_act

BIN = Path(sys.executable).parent
STATE, ENV = "observation.state", "observation.environment_state"


@pytest.mark.parametrize("task", sorted(TASK_WORLDS))
def test_gymnasium_check_env_passes(task):
    check_env(TriManSimEnv(task), skip_render_check=False)


@pytest.mark.parametrize("task", sorted(TASK_WORLDS))
def test_every_task_in_the_paper_staging_gives_lerobot_its_wrist_views_and_cameras(task):
    """Through LeRobot's env factory, as `lerobot-eval --env.staging=paper` builds it: the wrist view's named
    entries (a part's offsets, grasping, the task's marks, per arm) and the three wrist cameras, drawn."""
    view = make_env_config("triman_sim", task=task, staging="paper", fps=10)
    names = TriManSimEnv(task, staging="paper").world.wrist_view_names
    assert view.features["environment_state"].shape == (len(names),) and names[0].startswith("left_")
    assert {name.split("_", 1)[0] for name in names} == {"left", "right", "aux"}
    cameras = make_env_config("triman_sim", task=task, staging="paper", obs_type="wrist_cameras_agent_pos")
    vector = make_env(cameras, n_envs=1)["triman_sim"][0]
    obs, _ = vector.reset(seed=3)
    assert set(obs["pixels"]) == {"left_wrist", "right_wrist", "aux_wrist"}
    assert all(image.shape == (1, 96, 128, 3) and image.std() > 0 for image in obs["pixels"].values())
    vector.close()


def test_actions_are_clamped_to_the_pipers_limits_never_an_error():
    env = TriManSimEnv("lid_eraser", start_noise_deg=0.0)
    env.reset(seed=0)
    action = np.full(21, 1e6, dtype=np.float32)
    action[1] = np.nan  # keeps that target
    for _ in range(200):
        obs, _, _, _, info = env.step(action)
    low, high = zip(*(LIMITS[name.split("_", 1)[1]] for name in ACTION_NAMES), strict=True)
    assert np.all(obs["agent_pos"] <= np.array(high) + 1e-4) and np.all(obs["agent_pos"] >= np.array(low) - 1e-4)
    assert obs["agent_pos"][0] == pytest.approx(150.0, abs=0.1)  # J1 at its limit
    assert obs["agent_pos"][1] == pytest.approx(60.0)  # NaN: held where it was
    assert info["is_success"] is False and info["steps_to_success"] == -1
    with pytest.raises(ValueError, match="obs_type must be one of"):
        TriManSimEnv("lid_eraser", obs_type="pixels")


def test_the_arms_follow_with_the_pipers_slew():
    """60 % of 180 deg/s: a 90 deg step takes about 0.83 s, not one control step."""
    env = TriManSimEnv("bag_tape", start_noise_deg=0.0)
    obs, _ = env.reset(seed=0)
    action = obs["agent_pos"].copy()
    action[0] += 90.0
    travelled = []
    for _ in range(50):
        obs, *_ = env.step(action)
        travelled.append(obs["agent_pos"][0])
    assert travelled[0] == pytest.approx(108.0 / 50, rel=0.01)
    assert 85 < travelled[44] < 90 and travelled[-1] == pytest.approx(90.0, abs=0.5)


def test_env_config_defaults_build_the_env_through_lerobot():
    assert EnvConfig.get_choice_class("triman_sim") is TriManSimEnvConfig
    config = make_env_config("triman_sim", task="tray_wipe")
    assert config.features["agent_pos"].shape == (21,) and config.features["action"].shape == (21,)
    # The default obs_type is the one lerobot-triman-sim-demos records: each arm's wrist view, 14 values an arm
    # (towel, two handles, underside: dx, dy, dz each; grasping; underside wiped).
    assert config.obs_type == "wrist_view_agent_pos" and config.features["environment_state"].shape == (42,)
    envs = make_env(config, n_envs=2)
    vector = envs["triman_sim"][0]
    assert vector.call("_max_episode_steps") == (1000, 1000) and vector.call("task") == ("tray_wipe", "tray_wipe")
    obs, info = vector.reset(seed=0)
    assert obs["agent_pos"].shape == (2, 21) and obs["environment_state"].shape == (2, 42)
    assert list(info["is_success"]) == [False, False]
    vector.close()
    with pytest.raises(ValueError, match=r"--env\.task must be one of"):
        TriManSimEnvConfig(task="PushT-v0")


@pytest.fixture(scope="module")
def tiny_act(tmp_path_factory) -> Path:
    """An untrained ACT on the env's features (state and environment state), saved as lerobot-eval loads it."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    size = TriManSimEnvConfig(task="lid_eraser").features["environment_state"].shape[0]
    inputs = {
        "observation.state": PolicyFeature(FeatureType.STATE, (21,)),
        "observation.environment_state": PolicyFeature(FeatureType.ENV, (size,)),
    }
    stats = {
        "observation.state": {"mean": torch.full((21,), 20.0), "std": torch.full((21,), 30.0)},
        "observation.environment_state": {"mean": torch.zeros(size), "std": torch.ones(size)},
        "action": {"mean": torch.full((21,), 20.0), "std": torch.full((21,), 30.0)},
    }
    return save_untrained_act(tmp_path_factory.mktemp("policy") / "tiny_act", inputs, stats)


def test_stock_lerobot_eval_refuses_a_policy_trained_on_other_observations(tiny_act):
    """The policy reads the wrist views (30 values); the env told to give the world's state (11) is refused before
    any env or model is built, with every mismatch, the obs type that fits, and no traceback."""
    command = [
        str(BIN / "lerobot-eval"),
        "--env.type=triman_sim",
        "--env.task=lid_eraser",
        "--env.obs_type=environment_state_agent_pos",
        f"--policy.path={tiny_act}",
        "--policy.device=cpu",
    ]
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=300, env={**os.environ, "HF_HUB_OFFLINE": "1"}
    )
    size = TriManSimEnvConfig(task="lid_eraser").features["environment_state"].shape[0]
    other = TriManSimEnvConfig(task="lid_eraser", obs_type="environment_state_agent_pos")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert f"it reads {ENV} [{size}], which this env observes as [{other.features['environment_state'].shape[0]}]" in (
        result.stderr
    )
    assert "Fix: pass --env.obs_type=wrist_view_agent_pos," in result.stderr and "Making policy" not in result.stderr


def test_observation_mismatches_names_each_missing_or_reshaped_input():
    policy = {STATE: (21,), ENV: (30,), "observation.images.left_wrist": (3, 96, 128)}
    env = {STATE: (21,), ENV: (11,), "observation.images.top": (3, 96, 128)}
    assert observation_mismatches(policy, env) == [
        f"it reads {ENV} [30], which this env observes as [11]",
        "it reads observation.images.left_wrist [3, 96, 128], which this env does not observe",
    ]
    assert observation_mismatches({STATE: (21,)}, env) == []  # observations the policy does not read are fine


def test_scripted_demonstrations_load_in_lerobot_and_pass_lerobot_dats(tmp_path, capsys):
    root = tmp_path / "bag_tape"
    started = time.monotonic()
    dataset, summary = record_demonstrations("bag_tape", 3, "local/bag_tape", root, seed=1)
    elapsed = time.monotonic() - started
    assert dataset.meta.total_episodes == 3
    assert [s["success"] for s in summary] == [True, True, True]
    # Not paced by the wall clock (a paced recorder takes at least real time; unpaced, it takes a fraction of it
    # here, so a loaded machine still passes).
    assert elapsed < sum(s["length"] for s in summary) / 50
    loaded = LeRobotDataset("local/bag_tape", root=root)
    assert loaded.num_episodes == 3 and loaded.meta.robot_type == "triman_piper"
    assert loaded.meta.features["observation.state"]["names"] == STATE_NAMES == list(ACTION_NAMES)
    assert loaded.num_frames == sum(s["length"] for s in summary)
    modes = set(np.asarray(loaded.hf_dataset["teleop.mode"]).reshape(-1).tolist())
    assert len(modes) >= 2
    lines = [json.loads(line) for line in (root / SIDECAR_RELPATH).read_text().splitlines()]
    assert [line["episode_index"] for line in lines] == [0, 1, 2]
    assert [s["id"] for s in lines[0]["segments"]] == ["grasp_bag", "open_bag", "pick_tape", "insert_tape"]
    assert lines[0]["fingerprint"]["num_samples"] == summary[0]["length"]

    code = lerobot_dats(["--repo-id", "local/bag_tape", "--root", str(root), "--dry-run"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "| All / macro-mean | 3 |" in out


def test_sim_demos_refuses_bad_input(tmp_path, capsys):
    args = ["--task", "bag_tape", "--repo-id", "local/x", "--root", str(tmp_path / "x")]
    assert sim_demos([*args, "--num-episodes", "0"]) == 2
    assert "num_episodes must be at least 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sim_demos(["--task", "pour_tea", "--num-episodes", "1", "--repo-id", "local/x", "--root", str(tmp_path)])


def test_a_wrist_sees_a_mark_only_while_a_part_it_is_on_is_in_view():
    """A part shows in a wrist's view only within its field of view (0.15 m), and the towel's marks (folded, hung)
    only while one of its corners does: O, holding the hanger away from the towel, does not see it folded."""
    env = TriManSimEnv("towel_hang", obs_type="wrist_view_agent_pos", staging="paper", start_noise_deg=0)
    driver = ScriptedDriver("towel_hang", 10, 0, style=STYLES["paper"])
    obs, _ = env.reset(seed=0)
    driver.begin(obs["agent_pos"], env.script)
    names, seen, wanted = env.state_names, set(), {("L", True, True), ("O", True, False)}
    while not driver.done and not wanted <= seen:
        obs, *_ = env.step(driver.act())
        view = dict(zip(names, obs["environment_state"], strict=True))
        world = env.world
        for arm, prefix in (("L", "left"), ("O", "aux")):
            near = any(np.linalg.norm(world.parts()[c] - world.tips[arm]) <= 0.15 for c in ("corner_l", "corner_r"))
            assert view[f"{prefix}_towel_folded"] == float(world.folded and near)
            offset = world.parts()["corner_l"] - world.tips[arm]
            shown = [view[f"{prefix}_corner_l.d{k}"] for k in "xyz"]
            assert shown == pytest.approx(offset if np.linalg.norm(offset) <= 0.15 else np.zeros(3), abs=1e-6)
            seen.add((arm, world.folded, near))
    assert wanted <= seen  # L sees it folded, O (elsewhere) does not


def test_wrist_view_env_passes_check_env_and_names_every_entry_by_arm():
    env = TriManSimEnv("lid_eraser", obs_type="wrist_view_agent_pos")
    check_env(env, skip_render_check=True)
    config = TriManSimEnvConfig(task="lid_eraser", obs_type="wrist_view_agent_pos")
    assert config.features["environment_state"].shape == (len(env.state_names),) == (30,)  # 3 arms x (3 parts x 3 + 1)
    assert {name.split("_", 1)[0] for name in env.state_names} == {"left", "right", "aux"}
    obs, _ = env.reset(seed=0)
    view = dict(zip(env.state_names, obs["environment_state"], strict=True))
    for part in ("eraser_l", "eraser_r", "lid_handle"):
        for arm, prefix in (("L", "left"), ("R", "right"), ("O", "aux")):
            offset = env.world.parts()[part] - env.world.tips[arm]
            seen = offset if np.linalg.norm(offset) <= 0.15 else np.zeros(3)  # out of the wrist's view: 0
            assert [view[f"{prefix}_{part}.d{k}"] for k in "xyz"] == pytest.approx(seen, abs=1e-6)
    assert max(abs(v) for k, v in view.items() if not k.endswith("grasping")) <= 0.15 + 1e-6
    tray = TriManSimEnv("tray_wipe", obs_type="wrist_view_agent_pos").state_names
    assert tray[-2:] == ("aux_grasping", "aux_underside_wiped") and len(tray) == 3 * (4 * 3 + 2)


def _columns(root: Path) -> dict:
    """The dataset's per-frame columns but its language rows."""
    columns = LeRobotDataset("local/x", root=root).hf_dataset.with_format("numpy")[:]
    return {k: v for k, v in columns.items() if k not in LANGUAGE_COLUMNS}


def _arm_rows(episode: dict, joints: list[int], view: list[int]) -> set[tuple]:
    return {tuple(r) for r in np.concatenate([episode[STATE][:, joints], episode[ENV][:, view]], axis=1)}


def test_wrist_views_are_retimed_with_their_arms_by_lerobot_dats(tmp_path, capsys):
    """No --drop-features: every output frame shows each arm's joints and wrist view from one source frame of that
    arm (its own source time), while the episode is shorter than recorded (the arms moved apart)."""
    raw, out = tmp_path / "raw", tmp_path / "dats"
    record_demonstrations("bag_tape", 2, "local/bag_tape", raw, seed=3, obs_type="wrist_view_agent_pos")
    code = lerobot_dats(["--repo-id", "local/bag_tape", "--root", str(raw), "--output-root", str(out)])
    assert code == 0, capsys.readouterr().out
    source, retimed = ({k: np.stack(v) for k, v in _columns(p).items()} for p in (raw, out))
    names = LeRobotDataset("local/x", root=out).meta.features[ENV]["names"]
    assert names == list(TriManSimEnv("bag_tape", obs_type="wrist_view_agent_pos").state_names)
    assert len(retimed["index"]) < 0.9 * len(source["index"])  # frames
    for episode in (0, 1):
        src = {k: source[k][source["episode_index"] == episode] for k in (STATE, ENV)}
        dst = {k: retimed[k][retimed["episode_index"] == episode] for k in (STATE, ENV)}
        for prefix in ("left_", "right_", "aux_"):
            joints = [i for i, n in enumerate(ACTION_NAMES) if n.startswith(prefix)]
            view = [i for i, n in enumerate(names) if n.startswith(prefix)]
            assert _arm_rows(dst, joints, view) <= _arm_rows(src, joints, view), (episode, prefix)
        every = list(range(21)), list(range(len(names)))
        composites = _arm_rows(dst, *every) - _arm_rows(src, *every)
        assert len(composites) > len(dst[STATE]) // 4  # frames no single moment of the recording shows


def test_wrist_cameras_show_each_arms_own_picture_and_its_grasp():
    """The same scripted episode seen by the cameras and by the wrist views: the fingers are white exactly while
    the arm grasps."""
    env = TriManSimEnv("bag_tape", obs_type="wrist_cameras_agent_pos", render_mode=None, terminate_on_success=False)
    check_env(env, skip_render_check=True)
    config = TriManSimEnvConfig(task="bag_tape", obs_type="wrist_cameras_agent_pos")
    assert config.features["pixels/aux_wrist"].shape == (96, 128, 3) and "environment_state" not in config.features
    assert config.features_map["pixels/left_wrist"] == "observation.images.left_wrist"
    seen = run_episode(env, ScriptedDriver("bag_tape", 50, 0), 0)
    views = TriManSimEnv("bag_tape", obs_type="wrist_view_agent_pos", render_mode=None, terminate_on_success=False)
    told = run_episode(views, ScriptedDriver("bag_tape", 50, 0), 0)
    assert seen["success"] and len(seen["images"]) == len(told["environment_states"])
    columns = [views.state_names.index(f"{p}_grasping") for p in ("left", "right", "aux")]
    grasping = np.stack(told["environment_states"])[:, columns] > 0.5
    white = np.array([[(frame[c] == 255).all(axis=-1).any() for c in CAMERAS] for frame in seen["images"]])
    assert grasping.any(axis=0).all() and (~grasping).any(axis=0).all()
    np.testing.assert_array_equal(white, grasping)
    for frame in seen["images"][::50]:
        assert {c: image.shape for c, image in frame.items()} == dict.fromkeys(CAMERAS, (96, 128, 3))
        assert len({image.tobytes() for image in frame.values()}) == 3  # each arm's own view
