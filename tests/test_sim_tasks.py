"""The task worlds: the scripted operator's demonstrations solve them, and skipping a prerequisite fails them."""

import dataclasses

import numpy as np
import pytest

from lerobot_triman.envs.triman_sim import TriManSimEnv
from lerobot_triman.envs.triman_sim.demonstrations import ScriptedDriver, run_episode
from lerobot_triman.sim.tasks import TASK_WORLDS, make_task_world
from lerobot_triman.sim.tasks.base import CAPTURE_M
from lerobot_triman.teleoperators.triman_pairwise.scripted import STYLES
from lerobot_triman.teleoperators.triman_pairwise.task_scripts import TASKS


def scripted(task: str, seed: int = 0, script=None, **env_kwargs) -> tuple[dict, TriManSimEnv]:
    env = TriManSimEnv(task, terminate_on_success=False, render_mode=None, **env_kwargs)
    episode = run_episode(env, ScriptedDriver(task, env.fps, seed, script=script), seed)
    return episode, env


def reorder(task: str, *ids: str) -> list:
    """The task's script with the segments `ids` in that order, the others as they were."""
    by_id = {s.id: s for s in TASKS[task]}
    slots = iter(ids)
    return [by_id[next(slots)] if s.id in ids else s for s in TASKS[task]]


@pytest.mark.parametrize("task", sorted(TASK_WORLDS))
@pytest.mark.parametrize("seed", [0, 7])
def test_the_scripted_operator_solves_every_task_within_its_default_length(task, seed):
    episode, env = scripted(task, seed)
    assert episode["success"], env.world.flags
    assert 0 < episode["steps_to_success"] <= len(episode["actions"]) < env._max_episode_steps
    modes = set(episode["modes"])
    assert len(modes) >= 2  # pairwise: it switched pairs


def test_placing_before_the_lid_is_open_fails():
    """The lid after both placings: the erasers land on the closed lid and never get into the box."""
    episode, env = scripted(
        "lid_eraser", script=reorder("lid_eraser", "eraser_l", "eraser_r", "place_l", "place_r", "lid")
    )
    assert not episode["success"] and env.world.flags["erasers_in_box"] == 0.0
    assert {o.landed for o in env.world.loose.values()} == {"table"}  # slid off the lid when it opened


def test_closing_the_lid_before_the_second_eraser_fails():
    script = [s for s in TASKS["lid_eraser"] if s.id != "place_r"]
    script.append(next(s for s in TASKS["lid_eraser"] if s.id == "place_r"))
    episode, env = scripted("lid_eraser", script=script)
    assert not episode["success"] and env.world.flags["erasers_in_box"] == 0.5


def test_taping_an_unopened_bag_fails():
    """Grasped by both but not pulled open: the tape lands beside the bag."""
    script = [s for s in TASKS["bag_tape"] if s.id != "open_bag"]
    episode, env = scripted("bag_tape", script=script)
    assert not episode["success"] and env.world.loose["tape"].landed == "table"


def test_taping_a_bag_held_by_one_arm_fails():
    script = [dataclasses.replace(s, arms=("L",)) if s.arms == ("L", "O") else s for s in TASKS["bag_tape"]]
    episode, env = scripted("bag_tape", script=script)
    assert not episode["success"] and env.world.flags["rim_o_held"] == 0.0


def test_wiping_an_unlifted_tray_fails():
    episode, env = scripted("tray_wipe", script=reorder("tray_wipe", "pick_towel", "wipe", "lift_tray"))
    assert not episode["success"] and env.world.flags["wiped"] == 0.0 and not env.world.dropped


def test_a_tray_let_go_while_lifted_is_dropped():
    """O opens its gripper while L and O hold the tray up: it falls back onto its rack, and the task fails."""
    let_go = dataclasses.replace(TASKS["tray_wipe"][0], id="let_go", arms=("O",), offset=(0, 0, 0, 0, 0, 0, 40))
    script = [*TASKS["tray_wipe"][:2], let_go, *TASKS["tray_wipe"][2:]]
    episode, env = scripted("tray_wipe", script=script)
    assert not episode["success"] and env.world.dropped and env.world.flags["wiped"] == 0.0


@pytest.mark.parametrize("task", sorted(TASK_WORLDS))
def test_worlds_are_deterministic_and_their_sites_apart(task):
    """No site lies within another's capture radius, and the same seed gives the same episode."""
    world = make_task_world(task)
    sites = [v for k, v in vars(world).items() if k.endswith(("site", "sites", "handle", "mouth"))]
    points = [p for s in sites for p in (s.values() if isinstance(s, dict) else [s])]
    assert len(points) >= 3
    for i, a in enumerate(points):
        for b in points[i + 1 :]:
            assert np.linalg.norm(a - b) > CAPTURE_M
    first, _ = scripted(task, 3)
    again, _ = scripted(task, 3)
    other, _ = scripted(task, 4)
    assert first["environment_states"][-1] is not None
    for key in ("actions", "states", "environment_states"):  # closed loop: the world, not only the commands
        np.testing.assert_array_equal(np.stack(first[key]), np.stack(again[key]))
    assert first["success"] and first["steps_to_success"] == again["steps_to_success"] > 0
    assert not np.array_equal(first["states"][0], other["states"][0])  # and another seed another start


def test_unknown_task_is_refused():
    with pytest.raises(ValueError, match="one of lid_eraser, bag_tape, tray_wipe"):
        make_task_world("pour_tea")


def test_a_box_put_in_before_the_tote_is_open_lands_beside_it():
    first = ("pick_box", "carry_box", "insert_box", "grasp_tote", "open_tote")
    script = [next(s for s in TASKS["tote_cards"] if s.id == sid) for sid in first]
    episode, env = scripted("tote_cards", script=script)
    assert not episode["success"] and env.world.loose["box"].landed == "table"


def test_a_tote_held_by_one_arm_stays_shut():
    script = [dataclasses.replace(s, arms=("L",)) if s.arms == ("L", "R") else s for s in TASKS["tote_cards"]]
    episode, env = scripted("tote_cards", script=script)
    assert not episode["success"] and env.world.flags["rim_r_held"] == 0.0 and env.world.loose["box"].landed == "table"


def test_the_green_bin_cannot_go_on_the_white_one_before_it_is_emptied():
    script = reorder("bin_towel", "pick_green", "carry_green", "stage_green", "take_towels")
    episode, env = scripted("bin_towel", script=script)
    assert not episode["success"] and env.world.loose["green_bin"].landed == "table"
    assert env.world.flags["towels_in_green"] == 0.0


def test_unfolded_towels_do_not_count_in_the_green_bin():
    """The same motions without the wrist turn: the bin is staged, but the towels land beside it."""
    flat = {
        arm: (*offset[:5], 0.0, offset[6])
        for arm, offset in next(s for s in TASKS["bin_towel"] if s.id == "fold_towels").arm_offsets
    }
    script = [
        dataclasses.replace(s, arm_offsets=tuple(flat.items())) if s.id == "fold_towels" else s
        for s in TASKS["bin_towel"]
    ]
    episode, env = scripted("bin_towel", script=script)
    assert not episode["success"] and env.world.flags["green_on_white"] == 1.0
    assert env.world.flags["towels_in_green"] == 0.0 and not any(env.world.folded.values())


def test_a_towel_let_go_before_the_hanger_is_there_falls_unfolded():
    first = ("grasp_towel", "fold_towel", "hang_towel", "pick_hanger", "carry_hanger", "hang_on_rail")
    script = [next(s for s in TASKS["towel_hang"] if s.id == sid) for sid in first]
    episode, env = scripted("towel_hang", script=script)
    assert not episode["success"] and env.world.flags["hung"] == 0.0 and env.world.flags["folded"] == 0.0
    assert env.world.loose["hanger"].landed == "rail"  # the hanger alone reached the rail


def test_a_hanger_let_go_away_from_the_rail_fails_the_hung_towel():
    def elsewhere(s):
        return dataclasses.replace(s, offset=(0.0, *s.offset[1:])) if s.id == "hang_on_rail" else s

    episode, env = scripted("towel_hang", script=[elsewhere(s) for s in TASKS["towel_hang"]])
    assert not episode["success"] and env.world.flags["hung"] == 1.0 and env.world.loose["hanger"].landed == "table"


@pytest.mark.parametrize("task", sorted(TASK_WORLDS))
def test_the_paper_operator_solves_every_task_in_the_paper_staging(task):
    """The paper suite's settings: the paper's staging, its operator at 10 Hz, objects moved by up to 3 cm."""
    env = TriManSimEnv(task, 10, terminate_on_success=False, render_mode=None, staging="paper", object_jitter_m=0.03)
    episode = run_episode(env, ScriptedDriver(task, env.fps, 5, style=STYLES["paper"]), 5)
    assert episode["success"], env.world.flags
    assert len(episode["actions"]) < env._max_episode_steps


def test_the_underside_is_where_r_wipes_though_l_settled_its_grip_after_the_lift():
    """In the paper staging L settles its grip after the lift: the underside R wipes is laid out where L and O
    hold the tray for the wipe, so R's tip meets it (no start noise, no jitter: within 2 mm at 10 Hz)."""
    env = TriManSimEnv(
        "tray_hold", 10, terminate_on_success=False, render_mode=None, staging="paper", start_noise_deg=0
    )
    driver = ScriptedDriver("tray_hold", 10, 0, style=STYLES["paper"])
    obs, _ = env.reset(seed=0)
    driver.begin(obs["agent_pos"], env.script)
    closest = np.inf
    while not driver.done:
        env.step(driver.act())
        underside = env.world.underside_site + env.world.offset
        closest = min(closest, float(np.linalg.norm(env.world.tips["R"] - underside)))
    assert env.world.success and closest < 2e-3


def test_an_unfolded_towel_let_go_over_the_held_hanger_falls():
    """The corners kept apart (no J1 turn in the fold), the rest as scripted: the towel's middle still reaches the
    hanger O holds, but it was never folded, so it falls back onto the table."""
    apart = (0.0, 3.1, -22.7, 0.0, -5.0, 0.0, 0.0)

    def unfolded(s):
        return (
            dataclasses.replace(s, offset=apart, arm_offsets=(("L", apart), ("R", apart)))
            if s.id == "fold_towel"
            else s
        )

    episode, env = scripted("towel_hang", script=[unfolded(s) for s in TASKS["towel_hang"]], start_noise_deg=0.0)
    assert not episode["success"] and env.world.flags["hung"] == 0.0 and env.world.flags["folded"] == 0.0
    assert env.world.loose["hanger"].landed == "rail"
