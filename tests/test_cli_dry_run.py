"""`lerobot-dats --dry-run` on small datasets written by LeRobot's own writer."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from lerobot_triman.scripts.lerobot_dats import main

from .conftest import lid_eraser_episode, tree_digest, write_sidecar


def dats(root: Path, *args: str) -> int:
    return main(["--repo-id", "local/raw", "--root", str(root), *args])


def test_dry_run_prints_the_audit_and_writes_the_report(raw_dataset, tmp_path, capsys):
    before = tree_digest(raw_dataset)
    report_path = tmp_path / "out" / "report.json"
    code = dats(raw_dataset, "--dry-run", "--report", str(report_path))
    out = capsys.readouterr().out
    assert code == 0
    assert tree_digest(raw_dataset) == before  # the source is never touched
    assert "| Task | N | Raw | Gap | DATS | Gap−DATS |" in out and "| All / macro-mean | 3 | 12 |" in out

    report = json.loads(report_path.read_text())
    assert (report["fps"], report["tick_s"], report["horizon"]) == (50, 0.01, 100)
    ep = report["episodes"][0]
    assert ep["episode_index"] == 0 and ep["task"] == "lid eraser" and ep["status"] == "OPTIMAL"
    # lid (O, 2.36 s) runs while L and R fetch; place_l waits for lid; place_r for place_l: 2.36 + 0.9 + 0.9 s.
    assert ep["makespan_ticks"] == 416 and ep["durations_s"] == {"raw": 8.0, "gap": 6.36, "dats": 4.16}
    assert ep["eligible_pairs"] == 4 and set(ep["coverage"]) == {"raw", "gap", "dats"}
    lid = ep["segments"][0]
    assert lid == {
        "id": "lid",
        "arms": ["O"],
        "raw_start_tick": 84,
        "raw_end_tick": 320,
        "gap_start_tick": 0,
        "start_tick": 0,
        "end_tick": 236,
        "earlier_than_raw_s": 0.84,
        "earlier_than_gap_s": 0.0,
    }
    tasks = {t["task"]: t for t in report["summary"]["tasks"]}
    assert tasks["lid eraser"]["episodes"] == 2 and tasks["bag tape"]["episodes"] == 1
    assert tasks["bag tape"]["durations_s"]["raw"] == {"mean": 8.0, "sd": None, "n": 1}
    assert report["summary"]["macro_mean_coverage"]["dats"] == 1.0


def test_bad_sidecar_reports_every_error_and_writes_nothing(raw_dataset, tmp_path, capsys):
    bad = lid_eraser_episode(0)
    bad["segments"][1]["arms"] = ["Q"]
    bad["segments"][3]["after"] = ["nope"]
    sidecar = tmp_path / "bad.jsonl"
    sidecar.write_text(json.dumps(bad) + "\nnot json\n" + json.dumps(lid_eraser_episode(9)) + "\n")
    report_path = tmp_path / "report.json"
    code = dats(raw_dataset, "--annotations", str(sidecar), "--dry-run", "--report", str(report_path))
    err = capsys.readouterr().err
    assert code == 2 and not report_path.exists()
    assert f"{sidecar}:1 (episode 0, segment 'eraser_l'): error: unknown arm 'Q'" in err
    assert f"{sidecar}:1 (episode 0, segment 'place_l'): error: predecessor 'nope' does not exist" in err
    assert f"{sidecar}:2: error: not valid JSON" in err
    assert f"{sidecar}:3 (episode 9): error: episode 9 is not in the dataset" in err
    assert "4 error(s)" in err


def test_missing_sidecar_and_missing_dataset(raw_dataset, tmp_path, capsys):
    code = dats(raw_dataset, "--annotations", str(tmp_path / "x.jsonl"), "--dry-run")
    assert code == 2 and "no annotation sidecar at" in capsys.readouterr().err
    code = main(["--repo-id", "local/raw", "--root", str(tmp_path / "nowhere"), "--dry-run"])
    assert code == 2 and "is not a LeRobotDataset root" in capsys.readouterr().err


def test_arm_map_and_horizon_options(raw_dataset, tmp_path, capsys):
    """A two-arm view of the same data: O's segment becomes unknown-arm errors; a tiny horizon lowers coverage."""
    code = dats(raw_dataset, "--arm-map", "L=left_,R=right_", "--dry-run")
    assert code == 2 and "unknown arm 'O'" in capsys.readouterr().err
    report_path = tmp_path / "h1.json"
    assert dats(raw_dataset, "--horizon", "1", "--dry-run", "--report", str(report_path)) == 0
    coverage = json.loads(report_path.read_text())["episodes"][0]["coverage"]
    assert coverage["raw"] == 0.0 and 0 < coverage["dats"] < 1


def test_repo_id_resolves_like_lerobot_without_root(raw_dataset, tmp_path):
    """No --root: the dataset is found in $HF_LEROBOT_HOME/<repo_id>, as LeRobot finds it, with the Hub offline."""
    home = tmp_path / "home"
    shutil.copytree(raw_dataset, home / "me" / "raw")
    env = {**os.environ, "HF_LEROBOT_HOME": str(home), "HF_HUB_OFFLINE": "1"}
    script = Path(sys.executable).parent / "lerobot-dats"
    out = subprocess.run([str(script), "--repo-id", "me/raw", "--dry-run"], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert "| 2 | bag tape | OPTIMAL |" in out.stdout


def test_warnings_do_not_stop_the_run(raw_dataset, tmp_path, capsys):
    ep = lid_eraser_episode(1)
    ep["segments"][2]["after"] = ["place_l"]  # eraser_r must now wait for place_l, which the raw recording violates
    sidecar = write_sidecar(tmp_path, [ep])
    report_path = tmp_path / "r.json"
    args = ("--annotations", str(sidecar), "--episodes", "1", "--dry-run", "--report", str(report_path))
    assert dats(raw_dataset, *args) == 0
    assert "warning: starts at 4.5 s, before its predecessor 'place_l' ends" in capsys.readouterr().err
    report = json.loads(report_path.read_text())
    assert [w["segment"] for w in report["warnings"]] == ["eraser_r"]
    # The edge is enforced even though the recording broke it.
    segs = {s["id"]: s for s in report["episodes"][0]["segments"]}
    assert segs["eraser_r"]["start_tick"] >= segs["place_l"]["end_tick"]


def test_an_arm_without_segments_is_warned_about_per_episode(raw_dataset, tmp_path, capsys):
    """Without its `lid` segment, O would show raw frame 0 on the DATS timeline: a warning says how far it moved."""
    ep = lid_eraser_episode(0)
    ep["segments"] = [s for s in ep["segments"] if s["id"] != "lid"]
    for s in ep["segments"]:
        s["after"] = [p for p in s["after"] if p != "lid"]
    sidecar = write_sidecar(tmp_path, [ep, lid_eraser_episode(2)])
    report_path = tmp_path / "r.json"
    args = ("--annotations", str(sidecar), "--episodes", "0,2", "--dry-run", "--report", str(report_path))
    assert dats(raw_dataset, *args) == 0
    err = capsys.readouterr().err
    # The test data's values rise by one a frame: every O entry moved 399 over the 400 frames.
    assert (
        f"{sidecar}:1 (episode 0): warning: arm O has no segment: the DATS output shows its first frame for the whole "
        "episode (it moved up to 399 from frame 0 in observation.state[aux_joint_1.pos])" in err
    )
    assert [(w["episode"], w["severity"]) for w in json.loads(report_path.read_text())["warnings"]] == [(0, "warning")]
    # The Gap timeline moves every stream with one time map: nothing of O is lost there.
    assert dats(raw_dataset, *args, "--timeline", "gap") == 0
    assert "no segment" not in capsys.readouterr().err
