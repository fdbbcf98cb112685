"""The labelling page against a real uvicorn server on 127.0.0.1: claims, answers, undo, two labellers at once,
tokens off loopback, no file served by path, bad stores; and end to end in Debian's headless chromium through
Playwright, keys pressed on the page and the rows checked in the SQLite database."""

from __future__ import annotations

import base64
import http.client
import io
import os
import shutil
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import numpy as np
import pytest
import uvicorn
from PIL import Image
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.serialize import encode_scenario
from gendrive.features import SMALL
from gendrive.prefs.label_server import LabelSettings, create_app, is_loopback
from gendrive.prefs.pair_view import plan_waypoints
from gendrive.train import labeller_tokens
from gendrive.train.preference_store import CONTEXT, DATABASE, PreferenceStore, StoreError, write_scene_file

from .scenes import stopped_car_scene

#: the ordered sample pairs of the test scene left to the judges; (1, 0) is decided by a collision
JUDGED = [(0, 1), (0, 2), (2, 0), (1, 2), (2, 1)]


def labelling_store(root: Path, arrays: dict[str, np.ndarray] | None = None) -> Path:
    """A store holding `stopped_car_scene()` (or other arrays for it) with `JUDGED` pairs and a collision pair."""
    scene = stopped_car_scene()
    with PreferenceStore.open(root, SMALL, create=True) as store:
        store.add_scenarios([(scene.scenario.scenario_id, "test", encode_scenario(scene.scenario))])
        file = store.scene_file(scene.key)
        sha = write_scene_file(file, arrays or scene.arrays)
        scene_id = store.add_scene(scene.key, scene.scenario.scenario_id, scene.step, "val", 0, file, sha, 3, {})
        flags = {"a_collision": False, "a_off_road": False, "b_collision": False, "b_off_road": False}
        pairs = [{"a": a, "b": b, "discrepancy": 2.0, **flags, "decided_by": "judge"} for a, b in JUDGED]
        pairs.append({"a": 1, "b": 0, "discrepancy": 2.0, **flags, "a_collision": True, "decided_by": "collision"})
        pairs[-1]["filter_label"] = "B"
        store.add_pairs(scene_id, pairs)
    return root


@pytest.fixture
def store_root(tmp_path) -> Path:
    return labelling_store(tmp_path / "store")


@contextmanager
def serving(settings: LabelSettings) -> Iterator[str]:
    """The app of `settings` served by uvicorn on a free port of 127.0.0.1 in a thread; its base URL."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(create_app(settings), log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()


def human_rows(root: Path) -> list[tuple[int, str, str]]:
    with sqlite3.connect(root / DATABASE) as c:
        query = "SELECT pair_id, labeller, label FROM labels WHERE judge = 'human' ORDER BY label_id"
        return c.execute(query).fetchall()


def judged_ids(root: Path) -> list[int]:
    with PreferenceStore.open(root) as store:
        return [p.pair_id for p in store.pairs(decided_by="judge")]


def png_size(data_url: str) -> tuple[int, int]:
    prefix = "data:image/png;base64,"
    assert data_url.startswith(prefix)
    return Image.open(io.BytesIO(base64.b64decode(data_url[len(prefix) :]))).size


def test_a_labeller_is_shown_a_pair_answers_and_undoes(store_root):
    with serving(LabelSettings(store_root, size_px=256)) as url, httpx.Client(base_url=url, timeout=60) as client:
        page = client.get("/")
        assert page.status_code == 200 and "Which generated scene" in page.text
        first = client.post("/api/next", params={"labeller": "ana"}).json()
        pair = first["pair"]
        assert pair["pair_id"] == judged_ids(store_root)[0] and pair["samples"] == {"A": 0, "B": 1}
        assert png_size(pair["images"]["A"]) == png_size(pair["images"]["B"]) == (256, 256)
        assert pair["images"]["A"] != pair["images"]["B"]
        assert pair["fields"] == ["x", "y", "heading", "vx", "vy"]
        np.testing.assert_allclose(pair["waypoints"]["B"], plan_waypoints(stopped_car_scene(), 1), atol=1e-3)
        assert first["progress"] == {"labeller": "ana", "labelled": 0, "skipped": 0, "open": 5, "pairs": 5, "done": 0}
        assert client.post("/api/next", params={"labeller": "ana"}).json()["pair"]["pair_id"] == pair["pair_id"]
        done = client.post("/api/answer", params={"labeller": "ana"}, json={"pair_id": pair["pair_id"], "answer": "A"})
        assert done.status_code == 200 and done.json()["progress"]["labelled"] == 1
        assert human_rows(store_root) == [(pair["pair_id"], "ana", "A")]
        again = client.post("/api/answer", params={"labeller": "ana"}, json={"pair_id": pair["pair_id"], "answer": "B"})
        assert again.status_code == 409 and "nothing recorded" in again.json()["detail"]
        undone = client.post("/api/undo", params={"labeller": "ana"}).json()
        assert undone["undone"] == {"pair_id": pair["pair_id"], "answer": "A"} and human_rows(store_root) == []
        assert client.post("/api/next", params={"labeller": "ana"}).json()["pair"]["pair_id"] == pair["pair_id"]
        assert client.post("/api/next").status_code == 400  # no name
        assert client.post("/api/next", params={"labeller": "a b"}).status_code == 400
        bad = client.post("/api/answer", params={"labeller": "ana"}, json={"pair_id": pair["pair_id"], "answer": "C"})
        assert bad.status_code == 422


def test_two_labellers_at_once_never_get_the_same_pair(store_root):
    got: dict[str, list[int]] = {}
    start = threading.Barrier(2)

    def label(url: str, name: str) -> None:
        with httpx.Client(base_url=url, timeout=60) as client:
            start.wait()
            got[name] = []
            while (pair := client.post("/api/next", params={"labeller": name}).json()["pair"]) is not None:
                got[name].append(pair["pair_id"])
                body = {"pair_id": pair["pair_id"], "answer": "tie"}
                assert client.post("/api/answer", params={"labeller": name}, json=body).status_code == 200

    with serving(LabelSettings(store_root, size_px=64)) as url:
        threads = [threading.Thread(target=label, args=(url, name)) for name in ("ana", "ben")]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=120)
    assert set(got["ana"]).isdisjoint(got["ben"]) and got["ana"] and got["ben"]
    assert sorted(got["ana"] + got["ben"]) == judged_ids(store_root)  # never the collision-decided pair
    assert sorted(r[0] for r in human_rows(store_root)) == judged_ids(store_root)


def test_a_closed_page_gives_its_pair_to_the_next_labeller(store_root):
    with serving(LabelSettings(store_root, size_px=64)) as url, httpx.Client(base_url=url, timeout=60) as client:
        held = client.post("/api/next", params={"labeller": "ana"}).json()["pair"]["pair_id"]
        assert client.post("/api/next", params={"labeller": "ben"}).json()["pair"]["pair_id"] != held
        client.post("/api/release", params={"labeller": "ana"})
        client.post("/api/release", params={"labeller": "ben"})
        assert client.post("/api/next", params={"labeller": "ben"}).json()["pair"]["pair_id"] == held


def test_only_the_named_labellers_may_label_on_loopback(store_root):
    with serving(LabelSettings(store_root, labellers=("ana",), size_px=64)) as url:
        assert httpx.post(url + "/api/next", params={"labeller": "ana"}, timeout=60).status_code == 200
        refused = httpx.post(url + "/api/next", params={"labeller": "eve"}, timeout=60)
        assert refused.status_code == 403 and "not one of this page's labellers" in refused.text


def test_off_loopback_every_request_needs_a_live_token(store_root):
    with PreferenceStore.open(store_root) as store:
        ana = labeller_tokens.issue(store, "ana")
    assert not is_loopback("0.0.0.0") and is_loopback("127.0.0.1") and is_loopback("localhost")
    with serving(LabelSettings(store_root, require_token=True, size_px=64)) as url:
        for method, path in (("GET", "/"), ("POST", "/api/next"), ("GET", "/api/progress"), ("GET", "/nothing")):
            response = httpx.request(method, url + path, params={"labeller": "ana"})
            assert response.status_code == 401 and response.headers["www-authenticate"] == "Bearer"
        assert httpx.get(url + "/", params={"token": "guessed"}).status_code == 403
        assert httpx.post(url + "/api/next", headers={"Authorization": "Bearer guessed"}).status_code == 403
        assert httpx.get(url + "/", params={"token": ana}).status_code == 200
        auth = {"Authorization": f"Bearer {ana}"}
        shown = httpx.post(url + "/api/next", headers=auth, timeout=60).json()
        assert shown["progress"]["labeller"] == "ana" and shown["pair"] is not None
        impostor = httpx.post(url + "/api/next", headers=auth, params={"labeller": "ben"})
        assert impostor.status_code == 403
        with PreferenceStore.open(store_root) as store:  # `gendrive prefs label --revoke ana`, another process
            assert labeller_tokens.revoke(store, "ana") == 1
        assert httpx.post(url + "/api/next", headers=auth).status_code == 403


@pytest.mark.parametrize("require_token", [False, True])
def test_no_file_is_served_by_its_path(store_root, require_token):
    scene_file = next((store_root / "scenes").iterdir()).name
    paths = [
        "/prefs.sqlite",
        "/../prefs.sqlite",
        "/%2e%2e/prefs.sqlite",
        "/..%2fprefs.sqlite",
        "/static/../../prefs.sqlite",
        f"/scenes/{scene_file}",
        f"/..%2f..%2fstore/scenes/{scene_file}",
        "/label_page/index.html",
        "/../../../../etc/passwd",
        "/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
        "/api/../prefs.sqlite",
    ]
    with serving(LabelSettings(store_root, require_token=require_token, size_px=64)) as url:
        port = int(url.rsplit(":", 1)[1])
        for path in paths:
            connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
            connection.request("GET", path)  # sent as written: no client-side normalisation of `..`
            response = connection.getresponse()
            body = response.read()
            connection.close()
            assert response.status == (401 if require_token else 404), path
            assert b"SQLite format" not in body and not body.startswith(b"PK") and b"root:" not in body, path


def test_a_loopback_page_answers_only_loopback_host_names(store_root):
    with serving(LabelSettings(store_root, size_px=64)) as url:
        assert httpx.get(url + "/", headers={"Host": "localhost"}).status_code == 200
        assert httpx.get(url + "/", headers={"Host": "rebound.example.com"}).status_code == 400


def test_a_missing_store_and_a_scene_of_another_feature_config_are_refused(tmp_path):
    with pytest.raises(StoreError, match="no preference store here"):
        create_app(LabelSettings(tmp_path / "nowhere"))
    arrays = dict(stopped_car_scene().arrays)
    arrays[CONTEXT + "agents"] = arrays[CONTEXT + "agents"][:16]  # a sample of 16 agents, the store's config has 32
    root = labelling_store(tmp_path / "other", arrays)
    with pytest.raises(StoreError, match=r"scenes/.*\.npz: scene 'stopped-car@.*context\.agents \(16, .*another"):
        create_app(LabelSettings(root))


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed (/usr/bin/chromium)")
def test_labelling_by_key_presses_in_headless_chromium(store_root, tmp_path):
    from playwright.sync_api import sync_playwright

    judged = judged_ids(store_root)

    def wait_for_pair(page, pair_id: int) -> None:
        page.wait_for_function(
            "(id) => document.body.dataset.state === 'ready' && document.body.dataset.pair === id",
            arg=str(pair_id),
            timeout=60_000,
        )

    with serving(LabelSettings(store_root)) as url, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=shutil.which("chromium"), headless=True, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 800})
            page.goto(url + "/")
            page.wait_for_function("document.body.dataset.state === 'name'")
            page.fill("#name", "ana")
            page.press("#name", "Enter")
            wait_for_pair(page, judged[0])
            assert page.text_content("#labeller") == "ana" and "?labeller=ana" in page.url
            assert page.evaluate("document.getElementById('image-A').naturalWidth") == 512
            assert page.locator("#plan-A tr").count() == 11  # a header and 10 waypoints
            for i, key in enumerate(("a", "b", "=", "s")):
                page.keyboard.press(key)
                wait_for_pair(page, judged[i + 1])
            assert "you: 3 labelled, 1 skipped, 1 open" in page.text_content("#progress")
            page.keyboard.press("u")  # undoes the skip: its pair comes back
            wait_for_pair(page, judged[3])
            assert "undid skip on pair" in page.text_content("#message")
            page.keyboard.press("b")
            wait_for_pair(page, judged[4])
        finally:
            browser.close()
    assert human_rows(store_root) == [
        (judged[0], "ana", "A"),
        (judged[1], "ana", "B"),
        (judged[2], "ana", "tie"),
        (judged[3], "ana", "B"),
    ]
    with sqlite3.connect(store_root / DATABASE) as c:
        assert c.execute("SELECT COUNT(*) FROM label_skips").fetchone()[0] == 0
        claims = c.execute("SELECT pair_id, labeller FROM label_claims").fetchall()
    assert claims in ([], [(judged[4], "ana")])  # the last pair, unless closing the page gave it back


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_command_prints_a_token_per_labeller_and_serves_only_with_it(store_root):
    port = free_port()
    command = [str(Path(sys.executable).parent / "gendrive"), "prefs", "label", str(store_root)]
    command += ["--host", "0.0.0.0", "--port", str(port), "-l", "ana", "--size", "64"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        lines = []
        while not any("?token=" in line for line in lines):
            line = process.stdout.readline()
            assert line, "the command ended early:\n" + "".join(lines)
            lines.append(line)
        assert "5 pairs to label (1 scene(s))" in " ".join("".join(lines).split())
        token = next(line for line in lines if "?token=" in line).split("?token=")[1].strip()
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 30
        while True:
            try:
                refused = httpx.post(url + "/api/next", timeout=30)
                break
            except httpx.ConnectError:
                assert time.monotonic() < deadline, "the server did not start"
                time.sleep(0.1)
        assert refused.status_code == 401
        shown = httpx.post(url + "/api/next", headers={"Authorization": f"Bearer {token}"}, timeout=60)
        assert shown.status_code == 200 and shown.json()["progress"]["labeller"] == "ana"
    finally:
        process.terminate()
        process.wait(timeout=30)
    result = CliRunner().invoke(app, ["prefs", "label", str(store_root), "--revoke", "ana"])
    assert result.exit_code == 0 and "ana: 1 token(s) revoked" in result.output
    with PreferenceStore.open(store_root) as store:
        assert labeller_tokens.labeller_of(store, token) is None


def test_the_command_refuses_bad_input_with_a_message(store_root, tmp_path):
    def run(*args: str):
        return CliRunner().invoke(app, ["prefs", "label", *args])

    result = run(str(store_root), "--host", "0.0.0.0")
    assert result.exit_code == 1 and "needs tokens: name the labellers with --labeller" in " ".join(
        result.output.split()
    )
    result = run(str(store_root), "-l", "no/slash")
    assert result.exit_code == 1 and "use 1-64 letters" in result.output
    (tmp_path / "empty").mkdir()
    result = run(str(tmp_path / "empty"))
    assert result.exit_code == 1 and "no preference store here" in " ".join(result.output.split())
    with PreferenceStore.open(tmp_path / "no-pairs", SMALL, create=True):
        pass
    result = run(str(tmp_path / "no-pairs"))
    assert result.exit_code == 1 and "no pairs left to the judges" in " ".join(result.output.split())
