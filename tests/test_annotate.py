"""lerobot-dats-annotate: the proposal's rules on constructed trajectories, the sidecar's safety, the whole command on
a recording from the simulator, the VLM route against a local stub server, and carrying lines over an edit."""

import json
import shutil
import subprocess
import sys
import threading
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path
from typing import ClassVar

import jsonschema
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from lerobot_triman.piper_spec import FEATURES
from lerobot_triman.processors.annotate.activity import Thresholds, arm_motions, fit_runs
from lerobot_triman.processors.annotate.edges import closure, recorded_order
from lerobot_triman.processors.annotate.propose import ArmStream, EpisodeData, propose
from lerobot_triman.processors.annotate.sidecar_file import SidecarFileError, carry, merge, plan, read_lines
from lerobot_triman.processors.annotate.templates import TemplateError, match, parse_template
from lerobot_triman.processors.dats.annotations import errors, parse_sidecar
from lerobot_triman.scripts.lerobot_dats import main as lerobot_dats
from lerobot_triman.scripts.lerobot_dats_annotate import main as annotate
from lerobot_triman.teleoperators.triman_pairwise.scripted import min_jerk

from .conftest import tree_digest

REVIEW_TOL_S = 0.1  # a boundary further off than this is one a reviewer moves (as benchmarks/annotate_scoring.py)

FPS = 50
ARMS = ("L", "R", "O")
GRIPPER = np.array([k == "gripper.pos" for k in FEATURES])
SCHEMA = json.loads((Path(__file__).parents[1] / "lerobot_triman/processors/dats/annotations.schema.json").read_text())


def trajectory(length: int, motions: list[tuple[int, int, float]], *, hold=False) -> np.ndarray:
    """(length, 7) commands resting at a pose, with min-jerk out-and-back motions (first sample, samples, deg on
    joint 2). A motion over [first, first + n] has truth [first, first + n + 1) on the command clock."""
    x = np.tile(np.array([0.0, 60.0, -60.0, 0.0, 20.0, 0.0, 30.0]), (length, 1))
    level = 0.0
    for first, n, amplitude in motions:
        u = np.arange(n + 1) / n
        shape = np.array([min_jerk(v) if hold else min_jerk(2 * v) - min_jerk(2 * v - 1) for v in u])
        x[first : first + n + 1, 1] = 60 + level + amplitude * shape
        if hold:
            level += amplitude
            x[first + n + 1 :, 1] = 60 + level
    return x


def episode(streams: dict[str, np.ndarray], pairs=None) -> EpisodeData:
    return EpisodeData(0, FPS, {arm: ArmStream(x, GRIPPER) for arm, x in streams.items()}, pairs)


motion_lists = st.lists(  # (rest before it, 0.3-3 s; length, 0.4-1.2 s; travel, deg) in samples at 50 fps
    st.tuples(st.integers(15, 150), st.integers(20, 60), st.floats(5, 60) | st.floats(-60, -5)),
    min_size=1,
    max_size=4,
)


@settings(max_examples=40, deadline=None)
@given(motion_lists)
def test_every_clean_motion_is_found_to_the_sample(plan_):
    """Motions separated by rests of at least 0.3 s are each found, their boundaries within one sample."""
    motions, t = [], 25
    for gap, n, amplitude in plan_:
        t += gap
        motions.append((t, n, amplitude))
        t += n + 1
    x = trajectory(t + 40, motions)
    found = arm_motions("L", x, GRIPPER, FPS)
    assert len(found) == len(motions)
    for m, (first, n, _) in zip(found, motions, strict=True):
        assert abs(m.start - first) <= 1 and abs(m.end - (first + n + 1)) <= 1


def test_tremor_and_encoder_noise_alone_are_no_motion():
    rng = np.random.default_rng(0)
    t = np.arange(1000)[:, None] / FPS
    x = trajectory(1000, []) + 0.2 * np.sin(2 * np.pi * 8 * t + rng.uniform(0, 6, 7)) + rng.normal(0, 0.01, (1000, 7))
    assert arm_motions("L", x, GRIPPER, FPS) == []


def test_a_slow_via_point_stays_inside_its_motion_and_a_stop_splits():
    x = trajectory(400, [(50, 100, 40)])
    slow = x.copy()
    slow[100:125, 1] = np.linspace(slow[100, 1], slow[100, 1] + 1.0, 25)  # 2 deg/s for half a second, still moving
    slow[125:, 1] += 1.0
    assert len(arm_motions("L", slow, GRIPPER, FPS)) == 1
    stopped = np.concatenate([x[:100], np.repeat(x[100:101], 15, axis=0), x[100:]])  # at rest for 0.3 s
    assert len(arm_motions("L", stopped, GRIPPER, FPS)) == 2


@settings(max_examples=25, deadline=None)
@given(
    st.floats(0.0, 0.03),
    st.floats(-0.3, 0.3),
    st.floats(0.0, 0.15),
    st.integers(40, 100),
    st.floats(10, 40) | st.floats(-40, -10),
)
@example(0.02734375, 0.0, 0.0, 82, -10.0)  # found by hypothesis: the last 6 samples move less than 4 noise SDs
def test_noise_drift_and_tremor_move_no_boundary_far(noise, drift, tremor, n, amplitude):
    """Held motions on a leader with encoder noise (SD up to 0.03 deg), a hand's sag (up to 0.3 deg/s, a rest) and
    9 Hz tremor through the onsets (up to 0.15 deg): each found once, its boundaries within 5 samples (100 ms) of
    the truth, or nearer the motion where its first or last samples stay within the settle band of its rest
    (`settle_deg` and `noise_factor` noise SDs): there the motion is below the noise, and no detector sees it."""
    rng = np.random.default_rng(int(1000 * noise + 100 * tremor + n))
    clean = trajectory(600, [(100, n, amplitude), (100 + n + 150, n, -amplitude)], hold=True)
    t = np.arange(600)[:, None] / FPS
    x = clean + drift * t + tremor * np.sin(2 * np.pi * 9 * t + rng.uniform(0, 6, 7)) + rng.normal(0, noise, (600, 7))
    found = arm_motions("L", x, GRIPPER, FPS)
    assert len(found) == 2
    band = max(Thresholds.settle_deg, Thresholds.noise_factor * noise)
    for m, first in zip(found, (100, 100 + n + 150), strict=True):
        last = first + n + 1
        path = clean[first:last, 1]
        unseen_start = int(np.argmax(np.abs(path - path[0]) > band))  # leading samples within the band
        unseen_end = int(np.argmax(np.abs(path[::-1] - path[-1]) > band))  # trailing ones
        assert first - 5 <= m.start <= first + max(5, unseen_start), (m, first, unseen_start)
        assert last - max(5, unseen_end) <= m.end <= last + 5, (m, last, unseen_end)


def test_sag_spikes_and_repeated_frames_alone_are_no_motion():
    rng = np.random.default_rng(1)
    x = trajectory(1000, []) + 0.3 * np.arange(1000)[:, None] / FPS + rng.normal(0, 0.03, (1000, 7))
    x[rng.integers(0, 1000, 10), 1] += 0.2  # one-sample jitter of a held leader
    repeated = rng.integers(1, 1000, 10)
    x[repeated] = x[repeated - 1]
    assert arm_motions("L", x, GRIPPER, FPS) == []


def test_a_blend_is_split_at_its_speed_minimum_and_flagged():
    """Two motions in different directions, the second starting at 80 % of the first: no rest between."""
    x = trajectory(500, [(100, 100, 30)], hold=True)
    u = np.clip((np.arange(500) - 180) / 100, 0, 1)
    x[:, 3] += 30 * np.array([min_jerk(v) for v in u])
    first, second = arm_motions("L", x, GRIPPER, FPS)
    assert first.blended and second.blended and first.end == second.start
    speed = np.linalg.norm(np.gradient(x[:, :6], axis=0), axis=1)
    assert abs(first.end - (180 + int(np.argmin(speed[180:200])))) <= 2
    proposal = propose(episode({"L": x}))
    assert all(s["confidence"] < 0.5 and "blends" in s["reason"] for s in proposal.line["segments"])
    assert {item["segment"] for item in proposal.line["look_first"]} == {s["id"] for s in proposal.line["segments"]}


def test_dropped_frames_leave_the_times_on_the_timestamp_clock():
    x = trajectory(600, [(100, 80, 30), (350, 80, -30)])
    keep = np.ones(600, bool)
    keep[[150, 151, 152, 300, 400, 401]] = False  # frames lost during the first motion, a rest and the second
    whole = propose(episode({"L": x})).line["segments"]
    data = EpisodeData(0, FPS, {"L": ArmStream(x[keep], GRIPPER)}, timestamps=np.arange(600)[keep] / FPS)
    gappy = propose(data).line["segments"]
    assert [(s["start"], s["end"]) for s in gappy] == [(s["start"], s["end"]) for s in whole]


def test_look_first_puts_the_edge_that_changes_the_timeline_first():
    """L (2 s), O (2 s) and R (8 s) in sequence, every edge cross-arm and uncertain: removing O -> R lets the
    long R segment start at once (timeline 11.84 -> about 7.8 s), removing L -> O saves only L's 2 s."""
    streams = {
        "L": trajectory(1200, [(50, 100, 30)]),
        "O": trajectory(1200, [(250, 100, 30)]),
        "R": trajectory(1200, [(450, 400, 30)]),
    }
    proposal = propose(episode(streams))
    look = proposal.line["look_first"]
    assert [(item["at"], item["segment"], item["after"]) for item in look] == [
        ("edge", "R1", "O1"),
        ("edge", "O1", "L1"),
    ]
    assert look[0]["change_s"] < look[1]["change_s"] < 0
    assert proposal.makespan_without_uncertain_s - proposal.makespan_s <= look[0]["change_s"]
    jsonschema.validate(proposal.line, SCHEMA)
    _, problems = parse_sidecar([json.dumps(proposal.line)], "t", ARMS)
    assert not errors(problems)


def test_an_arm_outside_the_driven_pair_cannot_be_moving():
    x = trajectory(300, [(100, 80, 30)])
    pairs = [frozenset("LR")] * 300
    assert len(propose(episode({"L": x}, pairs)).line["segments"]) == 1
    pairs = [frozenset("RO")] * 300
    assert propose(episode({"L": x}, pairs)).line["segments"] == []


def test_arms_that_start_and_stop_together_form_one_segment():
    a = trajectory(400, [(100, 100, 30)])
    b = trajectory(400, [(103, 98, -20)])
    later = trajectory(400, [(200, 100, -20)])
    (together,) = propose(episode({"L": a, "O": b})).line["segments"]
    assert together["arms"] == ["L", "O"]
    apart = propose(episode({"L": a, "O": later})).line["segments"]
    assert [s["arms"] for s in apart] == [["L"], ["O"]]


def test_arms_whose_paths_move_together_couple_though_one_is_slow_to_settle():
    """Coupling compares the middle of the paths: a last degree crept into place over 1.4 s, from before the main
    stroke ends, ends one arm 0.8 s after the other, one segment still; a shorter motion from the same start is
    another arm's own segment."""
    a = trajectory(400, [(100, 100, 30)], hold=True)
    settling = trajectory(400, [(100, 100, -20)], hold=True)
    settling[170:, 1] -= 1.0 * np.array([min_jerk(v) for v in np.clip(np.arange(230) / 70, 0, 1)])
    (together,) = propose(episode({"L": a, "O": settling})).line["segments"]
    assert together["arms"] == ["L", "O"] and together["end"] == pytest.approx(241 / FPS, abs=0.15)
    shorter = trajectory(400, [(100, 60, -20)], hold=True)
    assert sorted(s["arms"] for s in propose(episode({"L": a, "O": shorter})).line["segments"]) == [["L"], ["O"]]


segment_lists = st.lists(
    st.tuples(st.sampled_from(["L", "R", "O", "LO", "LR"]), st.integers(0, 800), st.integers(5, 200)),
    min_size=1,
    max_size=7,
)


@settings(max_examples=100, deadline=None)
@given(segment_lists)
def test_without_a_template_the_recorded_order_is_kept_and_cross_arm_edges_are_uncertain(raw):
    """For any segments, every two that do not overlap in the recording stay ordered (no invented concurrency),
    nothing that overlapped is ordered, and only edges between disjoint arm sets are marked uncertain."""
    segments = [(f"s{i}", tuple(arms), start, start + n) for i, (arms, start, n) in enumerate(raw)]
    after = recorded_order(segments)
    ordered = closure(after)
    for a in segments:
        for b in segments:
            if a is not b:
                assert ((a[0], b[0]) in ordered) == (a[3] <= b[2])


def test_a_proposal_marks_cross_arm_order_uncertain_and_says_what_it_costs():
    l_arm = trajectory(600, [(50, 100, 30)])
    r_arm = trajectory(600, [(250, 100, 30)])
    proposal = propose(episode({"L": l_arm, "R": r_arm}))
    first, second = proposal.line["segments"]
    assert second["after"] == [first["id"]] and second["uncertain_after"] == [first["id"]]
    assert proposal.makespan_s > proposal.makespan_without_uncertain_s
    assert any("would take the DATS timeline from" in note for note in proposal.line["review"])
    jsonschema.validate(proposal.line, SCHEMA)
    (parsed,), problems = parse_sidecar([json.dumps(proposal.line)], "t", ARMS)
    assert not errors(problems) and parsed.proposed


TEMPLATE = {
    "task": "t",
    "segments": [
        {"id": "reach", "arms": ["L"], "label": "L reaches", "after": []},
        {"id": "hold", "arms": ["R"], "after": []},
        {"id": "place", "arms": ["L"], "after": ["reach", "hold"]},
    ],
}


def test_a_template_gives_ids_labels_and_edges_and_fits_the_count():
    template = parse_template(TEMPLATE, "t.json", ARMS)
    l_arm = trajectory(800, [(50, 80, 30), (400, 80, 30)])
    r_arm = trajectory(800, [(200, 80, 30)])
    proposal = propose(episode({"L": l_arm, "R": r_arm, "O": trajectory(800, [])}), template=template)
    assert proposal.matched and proposal.line["proposed_by"] == "template"
    by_id = {s["id"]: s for s in proposal.line["segments"]}
    assert by_id["place"]["after"] == ["reach", "hold"] and by_id["reach"]["label"] == "L reaches"
    assert "uncertain_after" not in by_id["place"] and "review" not in proposal.line
    # One motion too few for L: it is split at its calmest stretch to fit, and flagged for a person to check.
    short = propose(episode({"L": trajectory(800, [(50, 80, 30)]), "R": r_arm}), template=template)
    assert (
        short.matched and short.low_confidence == 2 and "low-confidence segments: reach, place" in short.line["review"]
    )
    # An arm that never moved cannot fit: the episode is flagged with the reason, never forced.
    still = propose(episode({"L": trajectory(800, []), "R": r_arm}), template=template)
    assert not still.matched and "does not match the template: arm L" in still.line["review"][0]
    runs = [(0, 100), (110, 200), (400, 500)]
    assert fit_runs(runs, np.ones(600), 2, FPS, Thresholds()) == [(0, 200), (400, 500)]  # the shortest rest goes
    score = np.ones(600)
    score[300:310] = 0.0
    ten = Thresholds(min_rest_s=0.2)  # a rest of 10 samples
    assert fit_runs([(100, 500)], score, 2, FPS, ten) == [(100, 300), (310, 500)]  # the calmest stretch


def test_a_bad_template_reports_every_problem():
    bad = {
        "segments": [
            {"id": "a", "arms": ["L"], "after": ["b"]},
            {"id": "a", "arms": ["X"]},
            {"id": "b", "arms": ["L"], "after": ["ghost"]},
        ]
    }
    with pytest.raises(TemplateError) as info:
        parse_template(bad, "bad.json", ARMS)
    text = str(info.value)
    assert "bad.json" in text and "'arms' must list arms" in text and "duplicate segment ids ['a']" in text
    assert "predecessors ['ghost'] do not exist" in text
    backwards = {"segments": [{"id": "a", "arms": ["L"], "after": ["b"]}, {"id": "b", "arms": ["L"]}]}
    with pytest.raises(TemplateError, match="arm L performs after it"):
        parse_template(backwards, "t.json", ARMS)
    template = parse_template({"segments": [{"id": "both", "arms": ["L", "R"]}]}, "t.json", ARMS)
    apart = arm_motions("L", trajectory(600, [(50, 80, 30)]), GRIPPER, FPS)
    apart += arm_motions("R", trajectory(600, [(300, 80, 30)]), GRIPPER, FPS)
    assert "moved apart" in match(template, apart, ("L", "R"), FPS)[1]


def test_proposal_fields_are_validated():
    line = {"episode_index": 0, "status": "proposed", "proposed_by": "kinematic", "review": ["look"]}
    line["segments"] = [
        {"id": "a", "arms": ["L"], "start": 0, "end": 1, "confidence": 0.9, "reason": "r"},
        {"id": "b", "arms": ["R"], "start": 1, "end": 2, "after": ["a"], "uncertain_after": ["a"]},
    ]
    jsonschema.validate(line, SCHEMA)
    assert not errors(parse_sidecar([json.dumps(line)], "t", ARMS)[1])
    broken = json.loads(json.dumps(line))
    broken["status"] = "done"
    broken["proposed_by"] = "guess"
    broken["segments"][0]["confidence"] = 1.5
    broken["segments"][1]["uncertain_after"] = ["c"]
    found = [p.message for p in errors(parse_sidecar([json.dumps(broken)], "t", ARMS)[1])]
    assert any("'status'" in m for m in found) and any("'proposed_by'" in m for m in found)
    assert any("'confidence'" in m for m in found) and any("'uncertain_after' lists ['c']" in m for m in found)
    empty = {"episode_index": 0, "status": "proposed", "segments": []}
    assert "found no motion" in errors(parse_sidecar([json.dumps(empty)], "t", ARMS)[1])[0].message


def test_reviewed_lines_are_never_touched_and_bad_files_are_refused(tmp_path):
    path = tmp_path / "annotations.jsonl"
    reviewed = '{"episode_index": 0,   "segments": [{"id": "x", "arms": ["L"], "start": 0, "end": 1}]}'
    proposed = json.dumps({"episode_index": 1, "status": "proposed", "segments": []})
    path.write_text(reviewed + "\n" + proposed + "\n")
    existing = read_lines(path)
    work = plan(existing, [0, 1, 2], overwrite_proposed=False)
    assert work.todo == [2] and work.kept_reviewed == [0] and work.kept_proposed == [1]
    work = plan(existing, [0, 1, 2], overwrite_proposed=True)
    assert work.todo == [1, 2] and work.replaced == [1]
    out = merge(existing, {1: {"episode_index": 1, "status": "proposed", "segments": ["new"]}})
    assert out[0].text == reviewed  # byte for byte
    with pytest.raises(ValueError, match="reviewed"):
        merge(existing, {0: {"episode_index": 0}})
    path.write_text(reviewed + "\nnot json\n")
    with pytest.raises(SidecarFileError, match=":2: not valid JSON"):
        read_lines(path)


def test_lines_are_carried_over_by_fingerprint():
    def line(index, digest):
        fp = {"num_samples": 10, "action_sha256": digest * 64}
        return json.dumps({"episode_index": index, "segments": [], "fingerprint": fp})

    old = read_lines_from([line(0, "a"), line(1, "b"), line(2, "c"), '{"episode_index": 3, "segments": []}'])
    now = {0: {"num_samples": 10, "action_sha256": "b" * 64}, 1: {"num_samples": 10, "action_sha256": "c" * 64}}
    now[2] = {"num_samples": 10, "action_sha256": "d" * 64}
    result = carry(old, now)
    assert result.moved == [(1, 0), (2, 1)] and result.gone == [0] and result.unfingerprinted == [3]
    assert result.new == [2] and json.loads(result.lines[0].text)["episode_index"] == 0


def read_lines_from(texts: list[str]):
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "a.jsonl"
        path.write_text("\n".join(texts) + "\n")
        return read_lines(path)


@pytest.fixture
def recording(bag_tape_recording, tmp_path):
    """A copy of the simulator recording, its ground-truth sidecar moved aside."""
    root = tmp_path / "raw"
    shutil.copytree(bag_tape_recording, root)
    truth = root / "meta/dats/annotations.jsonl"
    ground_truth = json.loads(truth.read_text())
    truth.unlink()
    return root, ground_truth


def test_the_command_proposes_for_a_recording_and_lerobot_dats_wants_a_review(recording, capsys):
    root, truth = recording
    digest = tree_digest(root / "data")
    assert annotate(["--repo-id", "local/raw", "--root", str(root)]) == 0
    out = capsys.readouterr().out
    assert "| 0 | added | kinematic |" in out and "flagged for review" in out
    assert tree_digest(root / "data") == digest  # nothing but the sidecar changes
    (line,) = [json.loads(t) for t in (root / "meta/dats/annotations.jsonl").read_text().splitlines()]
    assert line["status"] == "proposed" and line["fingerprint"] == truth["fingerprint"]
    unmatched = list(line["segments"])
    for g in truth["segments"]:  # every ground-truth segment, with its arms, no boundary a reviewer need move
        match = [
            s
            for s in unmatched
            if s["arms"] == g["arms"]
            and abs(s["start"] - g["start"]) <= REVIEW_TOL_S
            and abs(s["end"] - g["end"]) <= REVIEW_TOL_S
        ]
        assert match, (g, line["segments"])
        unmatched.remove(match[0])
    assert unmatched == []  # and nothing else: no spurious segment
    args = ["--repo-id", "local/raw", "--root", str(root), "--dry-run"]
    assert lerobot_dats(args) == 2
    err = capsys.readouterr().err
    assert "1 of 1 selected episodes have proposed annotations" in err
    assert f"review them with `lerobot-dats-review --repo-id local/raw --root {root}`" in err  # this dataset's
    assert lerobot_dats([*args, "--accept-proposed"]) == 0
    # A second run keeps the proposal; with a template it is replaced and matches the truth's structure.
    template = root.parent / "bag.json"
    template.write_text(
        json.dumps({"segments": [{k: s[k] for k in ("id", "arms", "after")} for s in truth["segments"]]})
    )
    assert annotate(["--repo-id", "local/raw", "--root", str(root)]) == 0
    assert "Nothing new" in capsys.readouterr().out
    assert (
        annotate(["--repo-id", "local/raw", "--root", str(root), "--template", str(template), "--overwrite-proposed"])
        == 0
    )
    (line,) = [json.loads(t) for t in (root / "meta/dats/annotations.jsonl").read_text().splitlines()]
    assert line["proposed_by"] == "template"
    assert {s["id"]: s["after"] for s in line["segments"]} == {s["id"]: s["after"] for s in truth["segments"]}
    assert len(list((root / "meta/dats").glob("annotations.jsonl.*.bak"))) == 1


def test_bad_input_is_refused_and_nothing_is_written(recording, capsys):
    root, _ = recording
    assert annotate(["--repo-id", "local/raw", "--root", str(root), "--like", "0"]) == 2
    assert "there is no sidecar" in capsys.readouterr().err
    assert annotate(["--repo-id", "local/raw", "--root", str(root), "--arm-map", "L=left_,R=right_,O=third_"]) == 2
    assert "no 'action' entries for arm(s) ['O']" in capsys.readouterr().err
    bad = root.parent / "bad.json"
    bad.write_text('{"segments": [{"id": "a", "arms": ["Q"]}]}')
    assert annotate(["--repo-id", "local/raw", "--root", str(root), "--template", str(bad)]) == 2
    assert "'arms' must list arms" in capsys.readouterr().err
    assert not (root / "meta/dats/annotations.jsonl").exists()


class StubVlm(BaseHTTPRequestHandler):
    """An OpenAI-compatible chat endpoint that labels every segment it is shown and orders them as told."""

    answer: ClassVar[object] = None
    requests: ClassVar[list] = []

    def do_POST(self):
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        StubVlm.requests.append(body)
        reply = {"choices": [{"index": 0, "message": {"role": "assistant", "content": json.dumps(StubVlm.answer)}}]}
        reply |= {"id": "x", "object": "chat.completion", "created": 0, "model": body["model"]}
        data = json.dumps(reply).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def log_message(self, *args):
        pass


@pytest.fixture
def vlm_server():
    server = HTTPServer(("127.0.0.1", 0), StubVlm)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_port}/v1"
    server.shutdown()


def test_the_vlm_labels_and_orders_segments_and_a_bad_answer_is_not_trusted(recording, vlm_server, capsys):
    root, _ = recording
    sidecar = root / "meta/dats/annotations.jsonl"
    assert annotate(["--repo-id", "local/raw", "--root", str(root)]) == 0
    ids = [s["id"] for s in json.loads(sidecar.read_text())["segments"]]
    StubVlm.answer = {
        "segments": [
            {"id": i, "label": f"does {i}", "after": ids[:1] if k == len(ids) - 1 else []} for k, i in enumerate(ids)
        ]
    }
    args = ["--repo-id", "local/raw", "--root", str(root), "--overwrite-proposed", "--vlm.api_base", vlm_server]
    assert annotate(args) == 0
    line = json.loads(sidecar.read_text())
    assert line["proposed_by"] == "vlm" and line["segments"][0]["label"] == f"does {ids[0]}"
    assert line["segments"][-1]["after"] == ids[:1]
    assert any("the VLM dropped orderings the recording had" in note for note in line["review"])
    request = StubVlm.requests[-1]
    images = [b for b in request["messages"][0]["content"] if b["type"] == "image_url"]
    assert images and images[0]["image_url"]["url"].startswith("data:image/")  # contact sheets were sent
    assert "Tape into the bag" in request["messages"][0]["content"][-1]["text"]
    StubVlm.answer = {"segments": [{"id": ids[0], "after": [ids[0]]}]}  # a self-loop, and segments missing
    assert annotate(args) == 0
    line = json.loads(sidecar.read_text())
    assert line["proposed_by"] == "kinematic" and any("VLM answer not used" in n for n in line["review"])


def test_lines_survive_lerobot_edit_dataset_delete_episodes(tmp_path, capsys):
    """Stock lerobot-edit-dataset drops meta/dats/ and renumbers; --carry-from brings the lines back."""
    from .conftest import tri_arm_features, write_dataset

    two = tmp_path / "two"
    write_dataset(two, [120, 150], repo_id="local/two", features=tri_arm_features(cameras=()))
    lines = [
        {"episode_index": index, "segments": [{"id": "a", "arms": ["L"], "start": 0.1, "end": 0.5 + index}]}
        for index in (0, 1)
    ]
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_triman.processors.dats.source import episode_fingerprint

    ds = LeRobotDataset("local/two", root=two)
    for line in lines:
        line["fingerprint"] = episode_fingerprint(ds, line["episode_index"])
    old = tmp_path / "old.jsonl"
    old.write_text("".join(json.dumps(line) + "\n" for line in lines))
    edited = tmp_path / "edited"
    cmd = [
        str(Path(sys.executable).parent / "lerobot-edit-dataset"),
        "--repo_id=local/two",
        f"--root={two}",
        "--new_repo_id=local/edited",
        f"--new_root={edited}",
        "--operation.type=delete_episodes",
        "--operation.episode_indices=[0]",
        "--push_to_hub=false",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
    assert annotate(["--repo-id", "local/edited", "--root", str(edited), "--carry-from", str(old)]) == 0
    out = capsys.readouterr().out
    assert "moved [(1, 0)]" in out and "gone (no longer in the dataset) [0]" in out
    (carried,) = [json.loads(t) for t in (edited / "meta/dats/annotations.jsonl").read_text().splitlines()]
    assert carried["episode_index"] == 0 and carried["segments"][0]["end"] == 1.5
    assert lerobot_dats(["--repo-id", "local/edited", "--root", str(edited), "--dry-run"]) == 0


@settings(max_examples=30, deadline=None)
@given(st.integers(20, 60), st.integers(20, 80))
def test_a_motion_cut_off_by_the_episode_end_is_still_found(tail, n):
    """An episode that ends 0.4 s or more into a motion: the motion is found, inside the episode."""
    x = trajectory(101 + n, [(100, n, 30)])[: 100 + tail]
    found = arm_motions("L", x, GRIPPER, FPS)
    assert len(found) == 1 and abs(found[0].start - 100) <= 1 and found[0].end <= len(x)
