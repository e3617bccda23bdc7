"""The paper suite's bookkeeping: the regime's rows against the paper's, the demonstrations' time to success moved
with its segment, data and checkpoints reused only by the code that made them, a stored part verified trial by
trial."""

import json

import pytest

from benchmarks import closed_loop as study
from benchmarks import paper_suite as suite


def write_audit(root, episodes):
    root.mkdir(parents=True, exist_ok=True)
    (root / "audit_train.json").write_text(json.dumps({"tick_s": 0.01, "episodes": episodes}))


def episode(index, durations, coverage, segments=()):
    return {
        "episode_index": index,
        "durations_s": dict(zip(("raw", "gap", "dats"), durations, strict=True)),
        "coverage": dict(zip(("raw", "gap", "dats"), coverage, strict=True)),
        "eligible_pairs": 4,
        "segments": list(segments),
    }


def segment(sid, raw_start, raw_end, start):
    return {"id": sid, "raw_start_tick": raw_start, "raw_end_tick": raw_end, "gap_start_tick": 0, "start_tick": start}


def test_a_regime_row_is_ours_beside_the_papers_with_the_bounds_it_meets(tmp_path):
    """bag_tape's paper row: Raw 49.8, Gap 44.1 (0.886), DATS 38.2 (0.767); coverage 0.3 / 8.1 / 24.4 %."""
    # 2.5 s with no arm moving between the rims and the tape as recorded, 0.2 s once retimed
    motions = [segment("open_bag", 0, 1000, 0), segment("pick_tape", 1250, 1500, 1020)]
    write_audit(
        tmp_path,
        [episode(0, (50, 45, 40), (0, 0.25, 0.5), motions), episode(1, (60, 51, 42), (0.25, 0.25, 0.25), motions)],
    )
    row = suite.task_regime("bag_tape", tmp_path)
    assert row["longest_still_s"] == {"raw": {"mean": 2.5, "max": 2.5}, "dats": {"mean": 0.2, "max": 0.2}}
    assert row["duration_s"]["raw"] == {"mean": 55.0, "sd": round((50**0.5), 3)}
    assert row["ratios"] == {"gap_raw": 0.873, "dats_raw": 0.745} and row["paper"]["ratios"]["gap_raw"] == 0.886
    assert row["coverage_pct"]["dats"]["mean"] == 37.5
    # coverage: DATS 37.5 within 15 of 24.4; Raw 12.5 % more than 10 points above the paper's 0.3 %
    assert row["meets"] == {"gap_raw": True, "dats_raw": True, "dats_coverage": True, "raw_coverage": False}


def test_a_demonstrations_success_moves_with_the_segment_it_falls_in(tmp_path):
    segments = [  # ticks of 0.01 s: a raw segment at 10-20 s placed at 2-12 s by DATS, 4-14 s by Gap
        {"raw_start_tick": 0, "raw_end_tick": 800, "gap_start_tick": 0, "start_tick": 0},
        {"raw_start_tick": 1000, "raw_end_tick": 2000, "gap_start_tick": 400, "start_tick": 200},
    ]
    write_audit(tmp_path, [episode(0, (21, 18, 13), (0, 0, 1), segments), episode(1, (21, 18, 13), (0, 0, 1))])
    summary = [{"episode_index": 0, "success_s": 15.5}, {"episode_index": 1, "success_s": None}]
    (tmp_path / "summary_train.json").write_text(json.dumps(summary))
    assert study.success_times(tmp_path) == {"raw": [15.5, None], "gap": [9.5, None], "dats": [7.5, None]}


def toy_args(tmp_path, *extra):
    return study.parse_args(["--demonstrations=1", "--heldout=1", f"--work={tmp_path}", *extra])


def test_data_are_made_again_by_other_code_and_refused_under_other_settings(tmp_path, monkeypatch):
    made = []
    monkeypatch.setattr(study, "run", lambda cmd, env, log: made.append(log.stem))
    args = toy_args(tmp_path)
    study.prepare("bag_tape", args, {})
    study.prepare("bag_tape", args, {})  # the same settings and code: reused
    assert made == ["train", "dats_train", "heldout", "dats_heldout"]
    monkeypatch.setattr(study, "code_fingerprint", lambda paths: "another")
    study.prepare("bag_tape", args, {})
    assert made == ["train", "dats_train", "heldout", "dats_heldout"] * 2
    with pytest.raises(SystemExit, match="made with other settings"):
        study.prepare("bag_tape", toy_args(tmp_path, "--fps=10"), {})


def test_a_stored_part_is_verified_trial_by_trial(tmp_path, monkeypatch, capsys):
    args = toy_args(tmp_path, f"--results={tmp_path}")
    trials = [
        {"policy": "raw", "execution": "chunk", "trial_seed": 10_000, "success": True, "completion_s": 20.5},
        {"policy": "dats", "execution": "chunk", "trial_seed": 10_000, "success": False, "completion_s": None},
    ]
    stored = {"settings": study.settings(args), "revision": "abc", "trials": trials}
    (tmp_path / "bag_tape_seed0.json").write_text(json.dumps(stored))
    rerun = {"revision": "def", "trials": [dict(t) for t in trials]}
    monkeypatch.setattr(study, "run_part", lambda task, seed, fresh, env: rerun)
    command = [f"--work={tmp_path}", f"--results={tmp_path}", "--demonstrations=1", "--heldout=1"]
    assert study.main([*command, "--verify", "bag_tape", "0"]) == 0
    assert "2 of 2 trials the same" in capsys.readouterr().out
    rerun["trials"][1] |= {"success": True, "completion_s": 30.0}
    assert study.main([*command, "--verify", "bag_tape", "0"]) == 1
    assert "('dats', 'chunk', 10000): stored (False, None), rerun (True, 30.0)" in capsys.readouterr().out


def test_results_are_stored_in_the_repository_only_from_committed_code(tmp_path, monkeypatch):
    stored = study.BENCHMARKS / "results" / "paper_suite"
    monkeypatch.setattr(study, "dirty_files", lambda: [" M docs/sim.md", "?? outputs/"])
    study.refuse_uncommitted(stored)  # what the code does not read may differ
    monkeypatch.setattr(study, "dirty_files", lambda: [" M lerobot_triman/sim/tasks/tray_wipe.py"])
    with pytest.raises(SystemExit, match=r"tray_wipe\.py.*commit it first"):
        study.refuse_uncommitted(stored)
    study.refuse_uncommitted(tmp_path)  # results kept outside the repository: a run on work in progress


def part(task, raw_times, dats_times, data_raw, data_dats):
    """A stored part's fields `targets` reads: chunked trials (None: a failure) and the data's times to success."""
    trials = [
        {"task": task, "policy": policy, "execution": "chunk", "success": t is not None, "completion_s": t}
        for policy, times in (("raw", raw_times), ("dats_equal_steps", dats_times))
        for t in times
    ]
    trials.append({"task": task, "policy": "raw", "execution": "te0.01", "success": True, "completion_s": 1.0})
    data = {"demonstration_success_s": {"raw": data_raw, "dats": data_dats, "gap": data_raw}}
    return {"config": {task: {}}, "trials": trials, "data": data}


def test_table_ii_compares_successes_and_times_against_the_datas_own_compression():
    results = [
        part("bag_tape", [50.0, 60.0, None], [30.0, None, None], [40.0, 44.0], [20.0, 22.0]),
        part("bag_tape", [55.0], [33.0], [42.0], [21.0]),  # a second training seed: pooled
        part("tray_hold", [40.0, 40.0], [30.0, 30.0], [35.0], [34.0]),
    ]
    result = suite.targets(results)
    bag, tray = result["tasks"]
    assert bag["raw"] == {"successes": 3, "trials": 4, "mean_s": 55.0} and bag["parts"] == 2
    assert bag["dats_equal_steps"]["mean_s"] == 31.5 and bag["time_ratio"] == round(31.5 / 55.0, 3)
    assert bag["data_ratio"] == round((21 + 21) / (42 + 42), 3) == 0.5  # each part's mean time, then summed
    assert not bag["realises_data"]  # 0.573 > 0.5 + 0.05: the policy is slower than its data promise
    assert tray["realises_data"]  # tray_hold's timeline DATS does not shorten: not held to its data's ratio
    assert result["raw_success"] == 5 / 6 and result["raw_success_met"]
    assert result["dats_success"] == 4 / 6 and not result["dats_success_met"]  # 17 points below Raw's
    assert result["macro_time_reduction"] == pytest.approx(1 - (31.5 + 30) / (55 + 40))
    assert result["paper_macro_time_reduction"] == pytest.approx(0.425, abs=0.001)  # 83.1 s -> 47.8 s
    table = suite.targets_table(result).splitlines()
    assert table[2] == "| bag_tape | 2 | 3/4 | 2/4 | 55.0 | 31.5 | 0.573 | 0.500 | 0.566 |"
