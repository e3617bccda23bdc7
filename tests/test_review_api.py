"""lerobot-dats-review's HTTP API with Starlette's test client: token, confinement, validation, saves, templates."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from starlette.testclient import TestClient

from lerobot_triman.processors.annotate.templates import template_from_episode, template_json
from lerobot_triman.processors.dats.annotations import parse_sidecar
from lerobot_triman.processors.dats.arm_map import DEFAULT_ARM_MAP
from lerobot_triman.processors.dats.source import default_sidecar, open_source
from lerobot_triman.review.server import create_app
from lerobot_triman.review.session import NotFound, ReviewSession
from lerobot_triman.scripts.lerobot_dats import main as lerobot_dats

from .conftest import first_line, lid_eraser_episode, tree_digest, write_dataset, write_sidecar

TOKEN = "test-token"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Four 8 s episodes: 0 reviewed, 1 proposed, 2 invalid (a cycle), 3 without a line."""
    root = tmp_path_factory.mktemp("review") / "raw"
    write_dataset(root, [400] * 4, tasks=["lid eraser"])
    cyclic = lid_eraser_episode(2)
    cyclic["segments"][0]["after"] = ["place_r"]
    write_sidecar(root, [lid_eraser_episode(0), {**lid_eraser_episode(1), "status": "proposed"}, cyclic])
    return root


@pytest.fixture
def root(dataset, tmp_path):
    copy = tmp_path / "raw"
    shutil.copytree(dataset, copy)
    return copy


def client_for(root: Path, **kwargs) -> TestClient:
    source = open_source("local/raw", root)
    session = ReviewSession(source, default_sidecar(source), DEFAULT_ARM_MAP)
    client = TestClient(create_app(session, TOKEN), **kwargs)
    client.headers["X-Review-Token"] = TOKEN
    return client


@pytest.fixture
def client(root):
    return client_for(root)


def sidecar_text(root: Path) -> str:
    return (root / "meta/dats/annotations.jsonl").read_text()


def test_every_route_needs_the_token_and_the_page_sets_a_cookie(root):
    anonymous = client_for(root)
    anonymous.headers.pop("X-Review-Token")
    video = "media/videos/observation.images.left_wrist/chunk-000/file-000.mp4"
    for path in ["/", "/api/episodes", "/api/episodes/0", f"/{video}", "/static/review.js", "/nowhere"]:
        for query in ("", "?token=wrong"):
            r = anonymous.get(path + query)
            assert r.status_code == 403 and "token" in r.json()["error"], path
    assert anonymous.post("/api/episodes/0/check", json={"line": {}}).status_code == 403
    page = anonymous.get(f"/?token={TOKEN}")
    assert page.status_code == 200 and "<title>lerobot-dats-review</title>" in page.text
    cookie = page.headers["set-cookie"].lower()
    assert cookie.startswith("lerobot_dats_review_80=") and "httponly" in cookie and "samesite=strict" in cookie
    assert anonymous.get("/static/review.js").status_code == 200  # the cookie now
    assert anonymous.get("/api/episodes").status_code == 200
    other_port = anonymous.get("http://testserver:8001/api/episodes")  # another server's cookie, not this one's
    assert other_port.status_code == 403


def test_the_episode_list_says_status_and_durations_and_viewing_writes_nothing(root, client):
    before = tree_digest(root)
    listing = client.get("/api/episodes").json()
    rows = {r["episode_index"]: r for r in listing["episodes"]}
    assert [rows[i]["status"] for i in range(4)] == ["reviewed", "proposed", "invalid", "none"]
    assert rows[0]["raw_s"] == 8.0 and rows[0]["dats_s"] == pytest.approx(4.16)
    assert rows[2]["dats_s"] is None and rows[3]["dats_s"] is None
    for i in range(4):
        episode = client.get(f"/api/episodes/{i}").json()
        assert episode["fps"] == 50 and len(episode["videos"]) == 3
        assert set(episode["traces"]) == {"L", "R", "O"} and len(episode["traces"]["L"]["values"][0]) == 400
        client.post(f"/api/episodes/{i}/check", json={"line": episode["line"] or lid_eraser_episode(i)})
    assert episode["line"] is None and episode["preview"] is None
    assert tree_digest(root) == before  # no silent upgrade, no autosave


def test_problems_are_lerobot_dats_messages_and_the_preview_is_its_report(root, client, capsys):
    cyclic = client.get("/api/episodes/2").json()
    (error,) = cyclic["problems"]
    assert "dependency cycle lid -> place_l -> place_r -> lid" in error["text"] and cyclic["preview"] is None
    assert lerobot_dats(["--repo-id", "local/raw", "--root", str(root), "--dry-run", "--accept-proposed"]) == 2
    assert error["text"] in capsys.readouterr().err  # the same message, located at the same line
    # An edit that makes episode 2 valid: its preview is lerobot-dats' report record for it.
    fixed = lid_eraser_episode(2)
    result = client.post("/api/episodes/2/check", json={"line": fixed}).json()
    assert result["problems"] == []
    sidecar = root / "meta/dats/annotations.jsonl"
    sidecar.write_text("".join(json.dumps(x) + "\n" for x in (lid_eraser_episode(0), fixed)))
    report = root.parent / "report.json"
    args = ["--repo-id", "local/raw", "--root", str(root), "--episodes", "2", "--dry-run", "--report", str(report)]
    assert lerobot_dats(args) == 0
    expected = json.loads(report.read_text())["episodes"][0]
    drop = ("solve_time_s",)
    assert {k: v for k, v in result["preview"].items() if k not in drop} == {
        k: v for k, v in expected.items() if k not in drop
    }
    # Warnings come through too, and times past the episode's end (a dataset check) are errors.
    late = lid_eraser_episode(2)
    late["segments"][4]["end"] = 9.0
    (problem,) = client.post("/api/episodes/2/check", json={"line": late}).json()["problems"]
    assert "after the episode's end (8.00 s)" in problem["text"]


def test_save_marks_reviewed_keeps_a_backup_and_never_overwrites_a_changed_file(root, client):
    sidecar = root / "meta/dats/annotations.jsonl"
    data_before = tree_digest(root / "data"), tree_digest(root / "videos")
    episode = client.get("/api/episodes/1").json()
    line = {**episode["line"], "review": ["look at the lid"]}
    line["segments"][4]["after"] = ["eraser_r", "place_l"]
    saved = client.put("/api/episodes/1", json={"line": line, "version": episode["version"]})
    assert saved.status_code == 200, saved.text
    lines = sidecar_text(root).splitlines()
    written = json.loads(lines[1])
    assert written["status"] == "reviewed" and "review" not in written
    assert written["segments"][4]["after"] == ["eraser_r", "place_l"]
    assert lines[0] == json.dumps(lid_eraser_episode(0)) and json.loads(lines[2])["episode_index"] == 2
    (backup,) = (root / "meta/dats").glob("annotations.jsonl.*.bak")
    assert json.loads(backup.read_text().splitlines()[1])["status"] == "proposed"
    assert saved.json()["version"] == client.get("/api/episodes").json()["version"]
    # A second tab still holds the old version: refused, file unchanged.
    now = sidecar_text(root)
    stale = client.put("/api/episodes/1", json={"line": line, "version": episode["version"]})
    assert stale.status_code == 409 and "changed since this page read it" in stale.json()["error"]
    assert sidecar_text(root) == now
    # An outside edit (another program) after this tab read the file: refused too.
    version = client.get("/api/episodes/0").json()["version"]
    sidecar.write_text(now + "\n")
    assert client.put("/api/episodes/0", json={"line": lid_eraser_episode(0), "version": version}).status_code == 409
    # A line with errors is not saved.
    current = client.get("/api/episodes/2").json()
    bad = client.put("/api/episodes/2", json={"line": current["line"], "version": current["version"]})
    assert bad.status_code == 400 and "dependency cycle" in bad.json()["error"]
    assert sidecar_text(root) == now + "\n"
    assert (tree_digest(root / "data"), tree_digest(root / "videos")) == data_before


def test_videos_are_served_in_ranges_and_nothing_outside_videos_is(root, client):
    path = client.get("/api/episodes/1").json()["videos"][0]["path"]
    size = (root / path).stat().st_size
    part = client.get(f"/media/{path}", headers={"Range": "bytes=100-199"})
    assert part.status_code == 206 and part.headers["content-range"] == f"bytes 100-199/{size}"
    assert part.content == (root / path).read_bytes()[100:200] and part.headers["content-type"] == "video/mp4"
    outside = root.parent / "secret.txt"
    outside.write_text("top-secret-bytes")
    (root / "videos" / "link.txt").symlink_to(outside)
    attempts = [
        "meta/info.json",  # inside the dataset, but not a video
        "videos/%2e%2e/%2e%2e/secret.txt",  # percent-encoded dot segments reach the route decoded, as '..'
        "videos/..%2f..%2fsecret.txt",
        "%2Fetc%2Fpasswd",
        "videos/link.txt",  # a link out of the folder
        "videos/observation.images.left_wrist",  # a folder
    ]
    for attempt in attempts:
        r = client.get("/media/" + attempt)
        assert r.status_code == 404 and "no video file" in r.json()["error"], attempt
        assert b"top-secret-bytes" not in r.content
    session = ReviewSession(open_source("local/raw", root), root / "x.jsonl", DEFAULT_ARM_MAP)
    for attempt in ["../secret.txt", "videos/../../secret.txt", str(outside), "/etc/passwd", "videos/link.txt"]:
        with pytest.raises(NotFound, match="no video file"):
            session.media_path(attempt)
    assert session.media_path(path) == (root / path).resolve()


@pytest.mark.parametrize(
    ("method", "path", "body", "status", "says"),
    [
        ("POST", "/api/episodes/0/check", b"{not json", 400, "not valid JSON"),
        ("POST", "/api/episodes/0/check", b"[1]", 400, "must be a JSON object"),
        ("POST", "/api/episodes/0/check", b"{}", 400, "lacks ['line']"),
        ("POST", "/api/episodes/0/check", b'{"line": 3}', 400, "must be a sidecar line"),
        ("POST", "/api/episodes/0/check", b'{"line": {"episode_index": 1}}', 400, "episode_index must be 0"),
        ("PUT", "/api/episodes/0", b'{"line": {}}', 400, "lacks ['version']"),
        ("GET", "/api/episodes/abc", None, 404, "not an episode index"),
        ("GET", "/api/episodes/99", None, 404, "episode 99 is not in the dataset (4 episodes)"),
        ("GET", "/api/nothing", None, 404, "Not Found"),
        ("DELETE", "/api/episodes/0", None, 405, "Method Not Allowed"),
        ("POST", "/api/templates", b'{"episode_index": 0, "line": {}, "name": "../x"}', 400, "template name"),
        ("POST", "/api/templates/nope/apply", b'{"version": "absent"}', 404, "no template 'nope'"),
    ],
)
def test_bad_requests_get_a_clear_4xx_json_error(client, method, path, body, status, says):
    r = client.request(method, path, content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == status and says in r.json()["error"]
    assert "Traceback" not in r.text


def test_writes_must_be_json(client):
    r = client.post("/api/episodes/0/check", content=b"line=1", headers={"Content-Type": "text/plain"})
    assert r.status_code == 400 and "application/json" in r.json()["error"]


def test_templates_are_written_from_an_episode_and_applied_to_unreviewed_ones(root, client):
    line = client.get("/api/episodes/0").json()["line"]
    made = client.post("/api/templates", json={"episode_index": 0, "line": line, "name": "lid"})
    assert made.status_code == 201 and made.json()["path"] == "meta/dats/templates/lid.json"
    (graph,) = [a.graph for a in parse_sidecar([json.dumps(line)], "x", ("L", "R", "O"))[0]]
    written = json.loads((root / "meta/dats/templates/lid.json").read_text())
    assert written == template_json(template_from_episode(graph, "lid eraser"))
    again = client.post("/api/templates", json={"episode_index": 0, "line": line, "name": "lid"})
    assert again.status_code == 409 and "exists" in again.json()["error"]
    assert client.get("/api/episodes").json()["templates"] == ["lid"]
    reviewed, _, handwritten = sidecar_text(root).splitlines()
    version = client.get("/api/episodes").json()["version"]
    applied = client.post("/api/templates/lid/apply", json={"version": version}).json()
    # Episode 2's line has no status, so a person wrote it: kept, though invalid.
    assert sorted(applied["matched"] + applied["flagged"]) == [1, 3] and applied["kept_reviewed"] == [0, 2]
    lines = sidecar_text(root).splitlines()
    assert (lines[0], lines[2]) == (reviewed, handwritten) and len(lines) == 4
    for text in (lines[1], lines[3]):
        obj = json.loads(text)
        assert obj["status"] == "proposed"
        assert (obj["proposed_by"] == "template") == (obj["episode_index"] in applied["matched"])
    assert client.post("/api/templates/lid/apply", json={"version": version}).status_code == 409


def test_the_command_prints_its_address_once_it_accepts_connections_and_opens_the_browser(root, tmp_path):
    command = [str(Path(sys.executable).parent / "lerobot-dats-review"), "--repo-id", "local/raw"]
    opened = tmp_path / "opened.txt"
    browser = tmp_path / "browser.sh"  # what $BROWSER names, Python's webbrowser runs with the address
    browser.write_text(f'#!/bin/sh\necho "$1" > {opened}\n')
    browser.chmod(0o755)
    process = subprocess.Popen(
        [*command, "--root", str(root)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "HF_HUB_OFFLINE": "1", "BROWSER": str(browser)},
    )
    try:
        url = first_line(process)
        assert url.startswith("http://127.0.0.1:") and "/?token=" in url
        base, token = url.split("/?token=")
        assert httpx.get(url).status_code == 200  # accepting connections as soon as it is printed
        assert httpx.get(f"{base}/api/episodes").status_code == 403
        assert httpx.get(f"{base}/api/episodes", headers={"X-Review-Token": token}).json()["episodes"][0]["status"]
        for _ in range(100):
            if opened.is_file() and opened.read_text():
                break
            time.sleep(0.05)
        assert opened.read_text().strip() == url
    finally:
        process.terminate()
        process.wait(timeout=30)
    bad = subprocess.run([*command, "--root", str(root.parent / "missing")], capture_output=True, text=True)
    assert bad.returncode == 2 and "not a LeRobotDataset root" in bad.stderr
