"""The `vlm` judge against a real chat-completions server on 127.0.0.1 (`gendrive.testing_chat.ChatServer`, stdlib
`http.server` in a thread): the three answers, the request's two pictures and waypoints, the cache (a rerun makes no
request), garbage, 500s and timeouts, the API key, and `gendrive prefs judge --judge vlm` on a small store."""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import re
import threading
import time

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.serialize import encode_scenario
from gendrive.features import SMALL
from gendrive.prefs.judges import PairToJudge, make_judge
from gendrive.prefs.pair_view import plan_waypoints
from gendrive.prefs.vlm_prompt import NO_CAMERA, parse_verdict, waypoints_text
from gendrive.testing_chat import ChatServer, Reply, image_urls, user_text
from gendrive.train.preference_store import PairRow, PreferenceStore, write_scene_file

from .scenes import BRAKES, HITS, LEAVES_ROAD, stopped_car_scene

FAST = {"backoff": 0.01, "timeout": 5.0, "image_size": 128, "no_key": True}


def final_x(body: dict, side: str) -> float:
    """The last waypoint's x of one side, read from the request's text."""
    block = user_text(body).split(f"Scene {side}:\n")[1].split("\n\n")[0]
    last = [line for line in block.splitlines() if line.startswith("t+")][-1]
    return float(re.search(r"\bx=(-?\d+\.\d+)", last).group(1))


def careful(body: dict) -> str:
    """The endpoint's canned judgement, decided from the request: the plan that ends further back is better (it
    stops behind the stopped car); within 0.5 m they are equally good."""
    a, b = final_x(body, "A"), final_x(body, "B")
    if abs(a - b) < 0.5:
        return "Both plans do the same. [A and B are equally good]"
    return "Scene A stops in time. [A is better]" if a < b else "Scene B keeps its distance. [B is better]"


def pairs_of(scene, *ab: tuple[int, int]) -> list[PairToJudge]:
    return [
        PairToJudge(PairRow(i + 1, 1, a, b, 3.0, False, False, False, False, "judge", None), scene)
        for i, (a, b) in enumerate(ab)
    ]


def test_the_three_answers_are_read_and_the_figures_recorded(tmp_path):
    scene = stopped_car_scene()
    with ChatServer(careful) as server:
        judge = make_judge(
            "vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path), price_in=2.0, price_out=10.0, **FAST
        )
        labels = judge.judge(pairs_of(scene, (BRAKES, HITS), (HITS, BRAKES), (HITS, HITS)))
        assert server.count == 3
    assert [x.label for x in labels] == ["A", "B", "tie"] and [x.pair_id for x in labels] == [1, 2, 3]
    first = labels[0].details
    assert first["answer"] == "Scene A stops in time. [A is better]" and first["model"] == "m"
    assert first["prompt_tokens"] > 1000 and first["completion_tokens"] == len(first["answer"]) // 4
    assert first["cost"] == pytest.approx((first["prompt_tokens"] * 2.0 + first["completion_tokens"] * 10.0) / 1000)
    assert first["latency_s"] > 0 and len(first["calls"]) == 1 and first["calls"][0]["tries"] == 1


def test_the_request_holds_two_pictures_the_waypoints_and_no_camera(tmp_path):
    scene = stopped_car_scene()
    with ChatServer(careful) as server:
        make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path), **FAST).judge(
            pairs_of(scene, (BRAKES, LEAVES_ROAD))
        )
        (body,) = server.requests
    assert body["model"] == "m" and body["temperature"] == 0.0 and body["messages"][0]["role"] == "system"
    urls = image_urls(body)
    assert len(urls) == 2 and urls[0] != urls[1]
    for url in urls:
        assert url.startswith("data:image/png;base64,")
        assert Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).size == (128, 128)
    text = user_text(body)
    for side, sample in (("A", BRAKES), ("B", LEAVES_ROAD)):
        assert f"Scene {side}:\n{waypoints_text(plan_waypoints(scene, sample), 0.5)}" in text
    assert "t+5.0s: x=8.00, y=0.00" in text and NO_CAMERA in text
    assert "[A is better], [B is better], [A and B are equally good]" in text


def test_a_rerun_reads_the_cache_and_makes_no_request(tmp_path):
    scene = stopped_car_scene()
    pairs = pairs_of(scene, (BRAKES, HITS), (LEAVES_ROAD, HITS), (HITS, HITS))
    with ChatServer(careful) as server:
        first = make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path), **FAST).judge(pairs)
        assert server.count == 3
        again = make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path), **FAST).judge(pairs)
        assert server.count == 3  # nothing asked
        other = make_judge("vlm", base_url=server.base_url, model="m2", cache_dir=str(tmp_path), **FAST)
        other.judge(pairs[:1])
        assert server.count == 4  # another model is another request
    assert again == first


def test_garbage_is_asked_again_then_failed_with_the_answer(tmp_path):
    scene = stopped_car_scene()
    seen: dict[str, int] = {}
    lock = threading.Lock()

    def garbage_once(body: dict) -> Reply | str:
        key = json.dumps(body["messages"])
        with lock:
            seen[key] = seen.get(key, 0) + 1
        if final_x(body, "A") > 30:  # HITS as A: never a verdict
            return "I think both [A is better] and [B is better]"
        return careful(body) if seen[key] > 1 else Reply(raw=b"<html>oops</html>")

    with ChatServer(garbage_once) as server:
        judge = make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path), parse_retries=2, **FAST)
        pairs = pairs_of(scene, (HITS, BRAKES), (BRAKES, HITS), (LEAVES_ROAD, HITS))
        labels = judge.judge(pairs)
        # pair 1: three tries, no verdict in any; pairs 2, 3: a body that is no chat completion, then an answer
        assert server.count == 3 + 2 + 2
        rerun = make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path), parse_retries=2, **FAST)
        assert rerun.judge(pairs) == labels and server.count == 7  # the garbage is cached too: no request
    assert labels[0].label == "failed" and "no verdict in 3 answer(s)" in labels[0].reason
    assert "[A is better] and [B is better]" in labels[0].reason and len(labels[0].details["calls"]) == 3
    assert [x.label for x in labels[1:]] == ["A", "A"] and len(labels[1].details["calls"]) == 2
    with ChatServer(lambda body: Reply(raw=b"<html>oops</html>")) as server:
        judge = make_judge(
            "vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path / "b"), parse_retries=1, **FAST
        )
        (label,) = judge.judge(pairs_of(scene, (BRAKES, HITS)))
        assert server.count == 2
    assert label.label == "failed" and "not a chat completion (JSONDecodeError): '<html>oops" in label.reason


def test_an_answer_without_a_verdict_is_asked_again(tmp_path):
    scene = stopped_car_scene()
    seen: list[int] = []

    def vague_first(body: dict) -> str:
        seen.append(1)
        return "Hard to say." if len(seen) == 1 else careful(body)

    with ChatServer(vague_first) as server:
        judge = make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path), **FAST)
        (label,) = judge.judge(pairs_of(scene, (BRAKES, HITS)))
        assert server.count == 2
        assert make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path), **FAST).judge(
            pairs_of(scene, (BRAKES, HITS))
        ) == [label]
        assert server.count == 2  # both tries cached
    assert label.label == "A" and len(label.details["calls"]) == 2


def test_500s_are_retried_with_back_off_then_answered_or_failed(tmp_path):
    scene = stopped_car_scene()
    calls: list[float] = []

    def flaky(body: dict) -> Reply | str:
        calls.append(time.perf_counter())
        return careful(body) if len(calls) > 2 else Reply("overloaded", status=500)

    with ChatServer(flaky) as server:
        judge = make_judge(
            "vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path / "a"), **{**FAST, "backoff": 0.1}
        )
        (label,) = judge.judge(pairs_of(scene, (BRAKES, HITS)))
    assert label.label == "A" and label.details["calls"][0]["tries"] == 3
    gaps = np.diff(calls)
    assert gaps[0] >= 0.1 and gaps[1] >= 0.2  # 0.1 s, then doubled
    with ChatServer(lambda body: Reply("down", status=503)) as server:
        judge = make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path / "b"), retries=2, **FAST)
        (label,) = judge.judge(pairs_of(scene, (BRAKES, HITS)))
        assert server.count == 3
    assert label.label == "failed" and "HTTP 503" in label.reason and "3 tries" in label.reason
    with ChatServer(lambda body: Reply("bad request", status=400)) as server:
        judge = make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path / "c"), **FAST)
        (label,) = judge.judge(pairs_of(scene, (BRAKES, HITS)))
        assert server.count == 1  # a 4xx is not retried
    assert label.label == "failed" and "HTTP 400" in label.reason


def test_a_timeout_fails_its_pair_and_the_others_are_labelled(tmp_path):
    scene = stopped_car_scene()

    def slow_for_leaves_road(body: dict) -> Reply | str:
        if 10 < final_x(body, "A") < 30:  # LEAVES_ROAD as A
            return Reply(careful(body), delay=1.5)
        return careful(body)

    with ChatServer(slow_for_leaves_road) as server:
        judge = make_judge(
            "vlm",
            base_url=server.base_url,
            model="m",
            cache_dir=str(tmp_path),
            **{**FAST, "timeout": 0.3, "retries": 1},
        )
        labels = judge.judge(pairs_of(scene, (BRAKES, HITS), (LEAVES_ROAD, HITS), (HITS, BRAKES)))
        assert server.count == 4  # the slow pair twice
    assert [x.label for x in labels] == ["A", "failed", "B"]
    assert "timed out after 0.3 s" in labels[1].reason and "2 tries" in labels[1].reason


def test_the_api_key_comes_from_the_named_variable(tmp_path, monkeypatch):
    scene = stopped_car_scene()
    monkeypatch.delenv("GENDRIVE_TEST_VLM_KEY", raising=False)
    options = {**FAST, "no_key": False}
    with pytest.raises(ValueError, match="API key variable GENDRIVE_TEST_VLM_KEY is not set"):
        make_judge("vlm", base_url="http://127.0.0.1:9/v1", model="m", api_key_env="GENDRIVE_TEST_VLM_KEY", **options)
    monkeypatch.setenv("GENDRIVE_TEST_VLM_KEY", "sekrit")
    with ChatServer(careful, api_key="sekrit") as server:
        ok = make_judge(
            "vlm",
            base_url=server.base_url,
            model="m",
            api_key_env="GENDRIVE_TEST_VLM_KEY",
            cache_dir=str(tmp_path / "a"),
            **options,
        )
        assert ok.judge(pairs_of(scene, (BRAKES, HITS)))[0].label == "A"
        keyless = make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path / "b"), **FAST)
        (label,) = keyless.judge(pairs_of(scene, (BRAKES, HITS)))
    assert label.label == "failed" and "HTTP 401" in label.reason
    with pytest.raises(ValueError, match="does not take"):
        make_judge("vlm", base_url="http://127.0.0.1:9/v1", model="m", tie_margin=0.1, **FAST)


def test_verdicts_are_read_only_when_unambiguous():
    assert parse_verdict("B drifts off the road. [A is better]") == "A"
    assert parse_verdict("[ b is  better ]") == "B"
    assert parse_verdict("[A and B are equally good]\n[A and B are equally good]") == "tie"
    assert parse_verdict("A is better") is None  # no brackets: not the format
    assert parse_verdict("[A is better] ... no wait, [B is better]") is None
    assert parse_verdict("") is None


def scene_store(root):
    """A store holding `stopped_car_scene()` with three pairs left to the judges."""
    scene = stopped_car_scene()
    store = PreferenceStore.open(root, SMALL, create=True)
    store.add_scenarios([(scene.scenario.scenario_id, "test", encode_scenario(scene.scenario))])
    file = store.scene_file(scene.key)
    sha = write_scene_file(file, scene.arrays)
    scene_id = store.add_scene(scene.key, scene.scenario.scenario_id, scene.step, "val", 0, file, sha, 3, {})
    flags = {"a_collision": False, "a_off_road": False, "b_collision": False, "b_off_road": False}
    rows = [(BRAKES, HITS), (HITS, BRAKES), (HITS, HITS)]
    pairs = [
        {"a": a, "b": b, "discrepancy": 3.0, **flags, "decided_by": "judge", "filter_label": None} for a, b in rows
    ]
    store.add_pairs(scene_id, pairs)
    return store


def test_prefs_judge_vlm_labels_a_store_and_a_rerun_asks_nothing(tmp_path, monkeypatch):
    scene_store(tmp_path / "store").close()
    store = str(tmp_path / "store")
    with ChatServer(careful) as server:
        args = ["prefs", "judge", store, "--judge", "vlm", "-j", "1", "-o", f"base_url={server.base_url}"]
        args += ["-o", "model=m", "-o", "no_key=true", "-o", "image_size=128", "--labeller", "m"]
        result = CliRunner().invoke(app, args, catch_exceptions=False)
        assert result.exit_code == 0, result.output
        assert "vlm/m: 3 pairs of 1 scenes; labels: A 1, B 1, tie 1" in " ".join(result.output.split())
        assert server.count == 3 and (tmp_path / "store" / "vlm-cache").is_dir()
        with PreferenceStore.open(tmp_path / "store") as opened:
            stored = {x["pair_id"]: x["label"] for x in opened.labels("vlm")}
        assert stored == {1: "A", 2: "B", 3: "tie"}
        again = CliRunner().invoke(app, [*args, "--retry-failed"], catch_exceptions=False)
        assert again.exit_code == 0 and "0 pairs" in again.output and server.count == 3
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    args = ["prefs", "judge", store, "--judge", "vlm", "-o", "model=m", "-o", "base_url=http://127.0.0.1:9/v1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 1 and "OPENAI_API_KEY is not set" in " ".join(result.output.split())


def test_a_pair_that_cannot_be_drawn_is_failed_without_a_request(tmp_path):
    scene = stopped_car_scene()
    broken = dataclasses.replace(scene, scene_id=2, scenario=dataclasses.replace(scene.scenario, dt=0.2))
    pairs = [pairs_of(broken, (BRAKES, HITS))[0], pairs_of(scene, (BRAKES, HITS), (HITS, BRAKES))[1]]
    with ChatServer(careful) as server:
        labels = make_judge("vlm", base_url=server.base_url, model="m", cache_dir=str(tmp_path), **FAST).judge(pairs)
        assert server.count == 1
    assert labels[0].label == "failed" and "cannot draw or describe the pair: ValueError" in labels[0].reason
    assert labels[1].label == "B"
