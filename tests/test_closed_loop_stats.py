"""`benchmarks/closed_loop_stats.py` (the study's statistics and tables) and `benchmarks/knn_chunk_policy.py` (the
zero-training nearest-neighbour reference), the latter also through LeRobot's own `rollout` in `triman_sim`."""

import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from benchmarks.closed_loop_stats import (
    config_table,
    group_trials,
    load_results,
    main,
    markdown_table,
    median_completion,
    seed_interval,
    summarise,
    survival,
    wilson,
)


def trial(task="bag_tape", policy="raw", completion=None, training_seed=0, trial_seed=0, cap=30.0, **extra):
    """A valid trial record; `completion` (s) None: a failure at the cap."""
    success = completion is not None
    end = "success" if success else "cap"
    return {
        "task": task,
        "policy": policy,
        "training_seed": training_seed,
        "trial_seed": trial_seed,
        "success": success,
        "completion_s": completion,
        "cap_s": cap,
        "end": end,
        **extra,
    }


CONFIG = {"steps": 1200, "batch_size": 8, "epochs": 2.5, "frames": 3840}


@pytest.mark.parametrize(
    ("k", "n", "expected"),
    [(0, 10, (0.0, 0.2775)), (10, 10, (0.7225, 1.0)), (5, 10, (0.2366, 0.7634)), (0, 0, (0.0, 1.0))],
)
def test_wilson_known_values(k, n, expected):
    assert wilson(k, n) == pytest.approx(expected, abs=1e-4)


@given(st.integers(1, 500).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_brackets_the_proportion(kn):
    k, n = kn
    lo, hi = wilson(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


@given(st.integers(1, 50).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))), st.integers(2, 20))
def test_wilson_shrinks_with_more_trials_at_the_same_proportion(kn, factor):
    k, n = kn
    lo, hi = wilson(k, n)
    more_lo, more_hi = wilson(k * factor, n * factor)
    assert more_hi - more_lo < hi - lo


def test_wilson_rejects_impossible_counts():
    with pytest.raises(ValueError, match="successes <= n"):
        wilson(11, 10)


outcomes = st.lists(st.one_of(st.none(), st.integers(1, 20).map(float)), min_size=1, max_size=30)


@given(outcomes)
def test_survival_falls_from_one_to_the_failure_fraction(completions):
    trials = [trial(completion=c) for c in completions]
    times = [0.0, *sorted({c for c in completions if c is not None}), math.inf]
    curve = survival(trials, times)
    assert curve[0] == 1.0 and curve == sorted(curve, reverse=True)
    assert curve[-1] == pytest.approx(completions.count(None) / len(completions))


@given(outcomes)
def test_median_is_where_the_survival_curve_reaches_one_half(completions):
    trials = [trial(completion=c) for c in completions]
    median = median_completion(trials)
    if completions.count(None) > len(completions) / 2:
        assert median is None
    else:
        assert survival(trials, [median])[0] <= 0.5 <= survival(trials, [median - 1e-9])[0]


def test_survival_and_median_by_hand():
    trials = [trial(completion=c) for c in (4.0, 2.0, None, 8.0)]
    assert survival(trials, [1.0, 2.0, 3.0, 4.0, 8.0, 100.0]) == [1.0, 0.75, 0.75, 0.5, 0.25, 0.25]
    assert median_completion(trials) == 6.0  # between the 2nd (4 s) and 3rd (8 s) of four
    assert median_completion(trials[:3]) == 4.0
    assert median_completion([*trials, trial()]) == 8.0  # 3 of 5 finished by 8 s
    assert median_completion([trials[0], trial()]) == 4.0  # exactly half finished, by 4 s
    assert median_completion([trials[0], trial(), trial()]) is None


def test_summarise_counts_seeds_times_and_ratios_to_raw():
    trials = [
        *(trial(policy="raw", completion=c, training_seed=0, trial_seed=i) for i, c in enumerate((10.0, 12.0))),
        *(trial(policy="raw", completion=c, training_seed=1, trial_seed=i) for i, c in enumerate((14.0, None))),
        *(trial(policy="dats", completion=c, training_seed=0, trial_seed=i) for i, c in enumerate((6.0, 7.0, 8.0))),
        trial(policy="dats", completion=9.0, trial_seed=0, execution="te0.01"),
        trial(policy="gap", trial_seed=0),
    ]
    raw, dats, dats_te, gap = summarise(trials)
    assert (raw.n, raw.successes, raw.seeds, raw.seed_successes, raw.seed_trials) == (4, 3, (0, 1), (2, 1), (2, 2))
    assert (raw.wilson_lo, raw.wilson_hi) == wilson(3, 4)
    assert raw.mean_s == 12.0 and raw.sd_s == pytest.approx(2.0) and raw.median_s == 13.0
    assert raw.capped_mean_s == (10.0 + 12.0 + 14.0 + 30.0) / 4  # the failure counts at its 30 s cap
    assert (raw.ratio_mean, raw.ratio_capped) == (1.0, 1.0)
    assert (dats.execution, dats.mean_s, dats.median_s, dats.capped_mean_s) == ("chunk", 7.0, 7.0, 7.0)
    assert (dats.ratio_mean, dats.ratio_capped) == (7.0 / 12.0, 7.0 / 16.5)
    assert gap.successes == 0 and (gap.mean_s, gap.sd_s, gap.median_s, gap.ratio_mean) == (None,) * 4
    assert (gap.capped_mean_s, gap.ratio_capped) == (30.0, 30.0 / 16.5)  # defined however many fail
    assert (dats_te.execution, dats_te.sd_s, dats_te.ratio_mean) == ("te0.01", None, None)  # no Raw te0.01 group
    assert [key[1:] for key in group_trials(trials)] == [
        ("raw", "chunk"),
        ("dats", "chunk"),
        ("dats", "te0.01"),
        ("gap", "chunk"),
    ]


def write(folder, name, result):
    folder.mkdir(exist_ok=True)
    (folder / name).write_text(result if isinstance(result, str) else json.dumps(result))


def test_load_results_reads_valid_files(tmp_path):
    write(tmp_path, "b.json", {"revision": "abc", "trials": [trial(trial_seed=1)], "config": {}, "other": 1})
    write(tmp_path, "a.json", {"revision": "abc", "trials": [trial(completion=3.0)], "config": {"bag_tape": {}}})
    results = load_results(tmp_path)
    assert [r["file"] for r in results] == ["a.json", "b.json"] and results[1]["other"] == 1
    assert list(group_trials([t for r in results for t in r["trials"]])) == [("bag_tape", "raw", "chunk")]


def test_load_results_reports_every_problem_at_once(tmp_path):
    good = trial(completion=3.0)
    bad = [
        {**trial(), "training_seed": True},
        {**trial(), "success": True},  # completion_s null, end 'cap'
        {**trial(), "end": "crash"},
        {k: v for k, v in trial().items() if k != "cap_s"},
        {**trial(), "completion_s": 5.0},
        trial(completion=40.0),
        good,  # repeats a.json's
    ]
    write(tmp_path, "a.json", {"revision": "abc", "trials": [good], "config": {"bag_tape": {"raw": CONFIG}}})
    write(
        tmp_path, "b.json", {"revision": 7, "trials": bad, "config": {"bag_tape": {"raw": {**CONFIG, "epochs": "2"}}}}
    )
    write(tmp_path, "c.json", {"revision": "abc", "trials": [good], "config": {}})
    write(tmp_path, "d.json", "{not json")
    write(tmp_path, "e.json", {"revision": "abc"})
    with pytest.raises(ValueError) as raised:
        load_results(tmp_path)
    problems = str(raised.value).splitlines()[1:]
    expected = [
        "b.json: 'revision' is 7",
        "b.json: trials[0]: 'training_seed' is True; it must be an integer",
        "b.json: trials[1]: 'success' is True but 'end' is 'cap'",
        "b.json: trials[1]: 'completion_s' is null but 'success' is true",
        "b.json: trials[2]: 'end' is 'crash'; it must be one of success, stall, cap",
        "b.json: trials[3]: 'cap_s' is missing; add it",
        "b.json: trials[4]: 'completion_s' is 5.0 but 'success' is false; it must be null",
        "b.json: trials[5]: 'completion_s' 40.0 exceeds 'cap_s' 30.0",
        "b.json: config.bag_tape.raw: 'epochs' is '2'; it must be a number",
        "c.json: trials[0]: repeats a.json: trials[0]",
        "d.json: is not valid JSON",
        "e.json: 'trials' is None; it must be a list",
        "e.json: 'config' is missing",
    ]
    assert len(problems) == len(expected) and str(raised.value).startswith(f"{len(expected)} problem(s)")
    for line, start in zip(problems, expected, strict=True):
        assert line.startswith(start), (line, start)


def test_load_results_needs_result_files(tmp_path):
    with pytest.raises(ValueError, match="no result files"):
        load_results(tmp_path)


def test_markdown_table_orders_tasks_policies_and_executions():
    trials = [
        trial(task="tray_wipe", policy="zeta"),
        trial(task="lid_eraser", policy="knn_dats", completion=5.0),
        trial(task="tray_wipe", policy="dats", execution="te0.01"),
        trial(task="tray_wipe", policy="alpha"),
        trial(task="tray_wipe", policy="dats"),
        trial(task="tray_wipe", policy="raw", completion=4.0),
        trial(task="tray_wipe", policy="raw", completion=6.0, training_seed=1),
        trial(task="tray_wipe", policy="knn_raw"),
        trial(task="tray_wipe", policy="dats", execution="chunk_10"),
        trial(task="lid_eraser", policy="gap_x"),
    ]
    lines = markdown_table(summarise(trials)).splitlines()
    assert lines[0].startswith("| task | policy | execution | success (k/n) | 95 % Wilson | per training seed |")
    order = [tuple(cell.strip() for cell in line.split("|")[1:4]) for line in lines[2:]]
    assert order == [
        ("tray_wipe", "raw", "chunk"),
        ("tray_wipe", "dats", "chunk"),
        ("tray_wipe", "dats", "chunk_10"),
        ("tray_wipe", "dats", "te0.01"),
        ("tray_wipe", "knn_raw", "chunk"),
        ("tray_wipe", "alpha", "chunk"),
        ("tray_wipe", "zeta", "chunk"),
        ("lid_eraser", "knn_dats", "chunk"),
        ("lid_eraser", "gap_x", "chunk"),
    ]
    raw = "| tray_wipe | raw | chunk | 2/2 | [0.34, 1.00] | 1/1, 1/1 | [1.00, 1.00] | 5.00 ± 1.41 | 5.00 | 5.00 | 1.00 "
    raw += "| 1.00 |"
    assert lines[2] == raw
    assert lines[3] == "| tray_wipe | dats | chunk | 0/1 | [0.00, 0.79] | 0/1 | - | - | - | 30.00 | - | 6.00 |"
    assert lines[9].endswith("| 1/1 | - | 5.00 ± - | 5.00 | 5.00 | - | - |")


def test_the_interval_across_training_seeds_is_wider_than_pooling_trials_when_the_seeds_disagree():
    """Three training seeds at 10/10, 5/10 and 0/10: pooled as 30 independent trials (Wilson) the interval is
    [0.33, 0.67]; resampling the seeds shows how far another three training runs could land."""
    trials = [
        trial(completion=5.0 if i < k else None, training_seed=seed, trial_seed=i)
        for seed, k in enumerate((10, 5, 0))
        for i in range(10)
    ]
    [row] = summarise(trials)
    assert (round(row.wilson_lo, 2), round(row.wilson_hi, 2)) == (0.33, 0.67)
    assert row.seed_lo < 0.2 and row.seed_hi > 0.8 and seed_interval(trials) == (row.seed_lo, row.seed_hi)
    same = [
        trial(completion=5.0 if i < 5 else None, training_seed=seed, trial_seed=i)
        for seed in range(3)
        for i in range(10)
    ]
    lo, hi = seed_interval(same)  # seeds that agree: about the trials' own spread
    assert 0.3 < lo < 0.4 and 0.6 < hi < 0.7
    assert seed_interval(trials[:10]) is None


def test_config_table_merges_the_files_and_names_disagreeing_ones():
    first = {"file": "a.json", "config": {"bag_tape": {"dats": CONFIG, "raw": {**CONFIG, "frames": 5000}}}}
    second = {"file": "b.json", "config": {"bag_tape": {"dats": CONFIG}, "lid_eraser": {"gap": CONFIG}}}
    assert config_table([first, second]).splitlines() == [
        "| task | policy | frames | batch | steps | epochs |",
        "|---|---|---:|---:|---:|---:|",
        "| bag_tape | raw | 5000 | 8 | 1200 | 2.50 |",
        "| bag_tape | dats | 3840 | 8 | 1200 | 2.50 |",
        "| lid_eraser | gap | 3840 | 8 | 1200 | 2.50 |",
    ]
    third = {"file": "c.json", "config": {"bag_tape": {"dats": {**CONFIG, "steps": 600}}}}
    with pytest.raises(ValueError, match=r"a.json and c.json disagree on the config of bag_tape/dats"):
        config_table([first, second, third])


def test_main_prints_both_tables(tmp_path, capsys):
    write(
        tmp_path,
        "a.json",
        {"revision": "abc", "trials": [trial(completion=3.0)], "config": {"bag_tape": {"raw": CONFIG}}},
    )
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| bag_tape | raw | chunk | 1/1 |" in out and "| bag_tape | raw | 3840 | 8 | 1200 | 2.50 |" in out


# -- KnnChunkPolicy ------------------------------------------------------------------------------------------------

# Episode 0: state (t, 0), action (t, 0); episode 1: state (t, 4), action (10 + t, 1); episode 2 repeats episode
# 0's first two observations with actions (20 + t, 2). environment_state: the episode's index mod 2.
EPISODES = [
    [((t, 0), (t, 0)) for t in range(4)],
    [((t, 4), (10 + t, 1)) for t in range(3)],
    [((t, 0), (20 + t, 2)) for t in range(2)],
]


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    vector = {"dtype": "float32", "shape": (2,), "names": None}
    features = {
        "observation.state": vector,
        "observation.environment_state": {"dtype": "float32", "shape": (1,), "names": None},
        "action": vector,
    }
    root = tmp_path_factory.mktemp("knn") / "tiny"
    dataset = LeRobotDataset.create("local/tiny", 10, features, root=root, use_videos=False)
    for index, episode in enumerate(EPISODES):
        for state, action in episode:
            frame = {"observation.state": np.array(state, np.float32), "action": np.array(action, np.float32)}
            dataset.add_frame(frame | {"observation.environment_state": np.float32([index % 2]), "task": "tiny"})
        dataset.save_episode()
    dataset.finalize()
    return LeRobotDataset("local/tiny", root=root)


def batch_of(*states):
    """A batch of observations (state, environment_state) as LeRobot's env preprocessor gives them."""
    return {
        "observation.state": torch.tensor([s[:2] for s in states], dtype=torch.float32),
        "observation.environment_state": torch.tensor([s[2:] for s in states], dtype=torch.float32),
        "task": ["tiny"] * len(states),
    }


def test_knn_chunks_are_the_nearest_frames_actions_padded_within_their_episode(tiny_dataset):
    from benchmarks.knn_chunk_policy import KnnChunkPolicy

    policy = KnnChunkPolicy(tiny_dataset, chunk_size=3, n_action_steps=3)
    chunks = policy.predict_chunk(batch_of((2, 0, 0), (1, 4, 1), (2.9, 0.2, 0.1)))
    assert chunks.dtype == torch.float32 and chunks.shape == (3, 3, 2)
    assert chunks[0].tolist() == [[2, 0], [3, 0], [3, 0]]  # the last action repeated, not episode 1's first
    assert chunks[1].tolist() == [[11, 1], [12, 1], [12, 1]]
    assert chunks[2].tolist() == [[3, 0], [3, 0], [3, 0]]  # nearest, not equal


def test_knn_takes_the_median_over_ties_and_k_neighbours(tiny_dataset):
    from benchmarks.knn_chunk_policy import KnnChunkPolicy

    tied = KnnChunkPolicy(tiny_dataset, chunk_size=3, n_action_steps=3).predict_chunk(batch_of((0, 0, 0)))
    assert tied[0].tolist() == [[10, 1], [11, 1], [11.5, 1]]  # episodes 0 and 2 at distance 0: their mean
    three = KnnChunkPolicy(tiny_dataset, chunk_size=3, n_action_steps=3, k=3).predict_chunk(batch_of((0, 4, 1)))
    assert three[0].tolist() == [[11, 1], [12, 1], [12, 1]]  # episode 1's frames 0-2: the median, not the mean


def test_knn_queues_n_action_steps_per_element_and_reset_clears_them(tiny_dataset):
    from benchmarks.knn_chunk_policy import KnnChunkPolicy

    policy = KnnChunkPolicy(tiny_dataset, chunk_size=3, n_action_steps=2, keys=("observation.state", "nope"))
    assert policy.keys == ("observation.state",)
    a, b = (2, 0, 0), (1, 4, 1)
    actions = [policy.select_action(batch_of(*pair)).tolist() for pair in [(a, b), (b, a), (b, a)]]
    assert actions == [[[2, 0], [11, 1]], [[3, 0], [12, 1]], [[11, 1], [2, 0]]]
    with pytest.raises(ValueError, match="call reset"):
        policy.select_action(batch_of(a))
    policy.reset()
    assert policy.select_action(batch_of(b)).tolist() == [[11, 1]]


def test_knn_checks_its_arguments(tiny_dataset):
    from benchmarks.knn_chunk_policy import KnnChunkPolicy

    with pytest.raises(ValueError, match="n_action_steps <= chunk_size"):
        KnnChunkPolicy(tiny_dataset, chunk_size=3, n_action_steps=4)
    with pytest.raises(ValueError, match="k <= 9"):
        KnnChunkPolicy(tiny_dataset, chunk_size=3, n_action_steps=3, k=10)
    with pytest.raises(ValueError, match="none of the observation keys"):
        KnnChunkPolicy(tiny_dataset, chunk_size=3, n_action_steps=3, keys=("observation.images.top",))


def reference_chunk(dataset, keys, query, chunk_size):
    """The k = 1 chunk by brute force in numpy: the median over every frame at the nearest distance."""
    frames = dataset.hf_dataset.with_format("numpy")[:]
    stats = dataset.meta.stats
    mean = np.concatenate([stats[key]["mean"] for key in keys])
    std = np.maximum(np.concatenate([stats[key]["std"] for key in keys]), 1e-6)
    observations = (np.concatenate([frames[key] for key in keys], axis=1) - mean) / std
    distances = np.linalg.norm(observations - (query - mean) / std, axis=1)
    nearest = np.flatnonzero(distances <= distances.min() * (1 + 1e-9) + 1e-9)
    chunks = []
    for i in nearest:
        last = np.flatnonzero(frames["episode_index"] == frames["episode_index"][i]).max()
        chunks.append(frames["action"][np.minimum(np.arange(i, i + chunk_size), last)])
    return np.median(chunks, axis=0)


def test_knn_policy_runs_in_lerobot_rollout(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.scripts.lerobot_eval import rollout

    from benchmarks.knn_chunk_policy import KnnChunkPolicy, identity_processors
    from lerobot_triman.envs.triman_sim import TriManSimEnvConfig
    from lerobot_triman.envs.triman_sim.demonstrations import record_demonstrations

    record_demonstrations("bag_tape", 1, "local/bt", tmp_path / "bt", fps=25, obs_type="wrist_view_agent_pos")
    dataset = LeRobotDataset("local/bt", root=tmp_path / "bt")
    policy = KnnChunkPolicy(dataset, chunk_size=10, n_action_steps=5)
    assert policy.keys == ("observation.state", "observation.environment_state")

    cfg = TriManSimEnvConfig(task="bag_tape", fps=25, obs_type="wrist_view_agent_pos", episode_length=30)
    env_preprocessor, env_postprocessor = make_env_pre_post_processors(cfg, None)
    preprocessor, postprocessor = identity_processors()
    vec = make_env(cfg, n_envs=2)["triman_sim"][0]
    try:
        data = rollout(
            vec,
            policy,
            env_preprocessor,
            env_postprocessor,
            preprocessor,
            postprocessor,
            seeds=[3, 4],
            return_observations=True,
        )
    finally:
        vec.close()

    actions, observations = data["action"], data["observation"]
    assert actions.shape == (2, 30, 21)
    for env in range(2):
        for step in range(0, 30, 5):
            query = torch.cat([observations[key][env, step] for key in policy.keys]).numpy()
            expected = reference_chunk(dataset, policy.keys, query, 10)[:5]
            np.testing.assert_allclose(actions[env, step : step + 5].numpy(), expected, rtol=1e-6, atol=1e-4)
