"""What makes closed-loop trials samples: object layouts per episode, the person-like operator, noisy observations,
the no-progress failure rule, and the TrayWipe-regime task (tray_hold)."""

import dataclasses
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lerobot_triman.envs.triman_sim import TriManSimEnv
from lerobot_triman.envs.triman_sim.demonstrations import ScriptedDriver, run_episode
from lerobot_triman.processors.dats.annotations import parse_sidecar
from lerobot_triman.processors.dats.audit import audit_episode
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.sim.tasks import TASK_WORLDS, make_task_world
from lerobot_triman.sim.tasks.layout import contact, draw_deltas, shifted_script
from lerobot_triman.teleoperators.triman_pairwise.scripted import HANDS, KIND, MODES, PERSON, TASKS, ScriptedOperator
from lerobot_triman.teleoperators.triman_pairwise.switching import MODE_INDEX

STUDY = {"start_noise_deg": 3.0, "object_jitter_m": 0.025, "state_noise": 0.1, "view_noise_m": 0.003}
FPS = 25


def person_episode(task: str, seed: int, style=PERSON, **env_kwargs):
    options = {"terminate_on_success": False, "render_mode": None, "max_episode_steps": 3000, **env_kwargs}
    env = TriManSimEnv(task, FPS, obs_type="wrist_view_agent_pos", **options)
    driver = ScriptedDriver(task, FPS, seed, style=style)
    return run_episode(env, driver, seed), env, driver


@settings(max_examples=25, deadline=None)
@given(task=st.sampled_from(sorted(TASK_WORLDS)), seed=st.integers(0, 2**32 - 1))
def test_a_shifted_layout_moves_every_contact_by_its_objects_delta(task, seed):
    world = make_task_world(task)
    deltas = draw_deltas(world.objects, np.random.default_rng(seed), 0.025)
    script = shifted_script(world.script, world.objects, deltas, world.bases)
    for name, places in world.objects.items():
        for segment_id, arm, width in places:
            moved = contact(script, arm, segment_id, width, world.bases) - contact(
                world.script, arm, segment_id, width, world.bases
            )
            np.testing.assert_allclose(moved, deltas[name], atol=1e-3)


@pytest.mark.parametrize("task", sorted(TASK_WORLDS))
def test_the_person_like_operator_solves_every_task_with_objects_moved(task):
    places = []
    for seed in (0, 1):
        episode, env, _ = person_episode(task, seed, **STUDY)
        assert episode["success"], env.world.flags
        places.append(np.concatenate([site for site in env.world.parts().values()]))
    assert np.abs(places[0] - places[1]).max() > 0.005  # two seeds, two layouts


def test_recording_starts_in_the_first_segments_pair_and_a_switch_waits_for_the_hand():
    episode, _, driver = person_episode("tray_hold", 0)
    modes = np.array(episode["modes"])
    assert modes[0] == MODE_INDEX["LO"]  # L and O lift first: LO from the start
    actions = np.stack(episode["actions"]).reshape(len(modes), 3, 7)
    step = np.abs(np.diff(actions, axis=0)).max(axis=(0, 1))
    assert step[:6].max() <= 2.0 * 50 / FPS + 1e-4 and step[6] <= 3.0 * 50 / FPS + 1e-4  # slew, scaled to 25 Hz
    switch = int(np.flatnonzero(np.diff(modes))[0]) + 1  # LO -> LR: channel B leaves O (lifted) for R (home)
    assert MODES[modes[switch]] == "LR"
    _kind, _first, _last, (_mode, moved) = next(p for p in driver.operator.plan if p[0] == "switch" and p[3][0] == "LR")
    (_start, arm, reaction, move) = moved["B"]
    assert set(moved) == {"B"} and arm == "R" and move >= round(20 / 60 * FPS)  # 20+ deg at 60 deg/s
    held = actions[switch : switch + reaction + move // 2, 1, :6]  # R: the gate holds until B is near
    assert np.abs(held - held[0]).max() == 0.0
    assert np.abs(actions[switch + reaction + move + 5 :, 1, :6] - held[0]).max() > 10  # then R follows B


def test_the_kind_operator_still_starts_in_lr_with_its_leaders_on_the_arms():
    episode, _, _ = person_episode("lid_eraser", 0, style=KIND)
    assert episode["modes"][0] == MODE_INDEX["LR"] and episode["success"]


def test_tremor_and_observation_noise_have_the_documented_size():
    quiet = dataclasses.replace(PERSON, tremor=0.0)
    calm, _, _ = person_episode("bag_tape", 0, style=quiet)
    shaky, _, _ = person_episode("bag_tape", 0, style=PERSON)
    n = min(len(calm["actions"]), len(shaky["actions"]))
    difference = np.stack(shaky["actions"][:n]) - np.stack(calm["actions"][:n])
    tremor = difference[difference != 0]  # on the engaged arms, through the gate
    assert np.std(tremor) == pytest.approx(0.3, rel=0.15)  # deg: PERSON's documented 0.3
    assert np.median(np.abs(tremor)) / np.std(tremor) == pytest.approx(0.674, abs=0.07)  # Gaussian
    env = TriManSimEnv("bag_tape", FPS, obs_type="wrist_view_agent_pos", render_mode=None, **STUDY)
    env.reset(seed=5)
    states = np.stack([env.step(env.target.reshape(-1))[0]["agent_pos"] - env.present.reshape(-1) for _ in range(200)])
    assert np.std(states[50:]) == pytest.approx(0.1, rel=0.2)


def test_a_trial_with_no_progress_for_stall_s_is_cut_there():
    env = TriManSimEnv("bag_tape", FPS, render_mode=None, stall_s=2.0, max_episode_steps=500)
    env.reset(seed=0)
    hold = env.target.reshape(-1).copy()
    truncated = False
    while not truncated:
        _, _, terminated, truncated, info = env.step(hold)
    assert env.steps == 2 * FPS and info["stalled"] and not terminated and not info["is_success"]


def test_progress_resets_the_stall_clock():
    episode, env, _ = person_episode("bag_tape", 0, stall_s=10.0)  # the person's pauses never reach 10 s
    assert episode["success"] and not env.stalled


def test_tray_hold_is_the_traywipe_regime_timeline_kept_coverage_raised():
    episode, _, driver = person_episode("tray_hold", 0, **STUDY)
    line = driver.operator.annotation(0)
    [annotated], problems = parse_sidecar([json.dumps(line)], "tray_hold", ("L", "R", "O"))
    assert not [p for p in problems if p.severity == "error"] and len(line["segments"]) == len(TASKS["tray_hold"])
    steady = next(s for s in line["segments"] if s["id"] == "steady_tray")
    wipe = next(s for s in line["segments"] if s["id"] == "wipe")
    assert steady["end"] == wipe["end"]  # the support lasts until R has wiped
    graph = annotated.graph
    audit = audit_episode(
        graph, schedule(graph), task="tray_hold", fps=FPS, recorded_samples=len(episode["actions"]), horizon=50
    )
    assert audit.durations_s["dats"] == pytest.approx(audit.durations_s["gap"], abs=0.03)
    assert audit.coverage["raw"] == 0.0 < audit.coverage["dats"]
    assert episode["steps_to_success"] < len(episode["actions"])  # success at the wipe, before the lowering


def test_hands_leaders_carry_physiological_tremor():
    """HANDS (the built-in example's operator): 0.1 deg RMS of tremor, its power at 8-10 Hz."""
    operator = ScriptedOperator("lid_eraser", 50, seed=0, style=HANDS)
    tremor = np.array([operator._tremor(0) for _ in range(5000)])
    power = np.abs(np.fft.rfft(tremor[:, 1])) ** 2
    peak = np.fft.rfftfreq(len(tremor), 1 / 50)[np.argmax(power)]
    assert 0.09 < tremor.std() < 0.11 and 8 <= peak <= 10
