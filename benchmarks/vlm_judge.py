"""Requests per second of the `vlm` judge against the local chat-completions test server, and the cost of a rerun.

    python benchmarks/vlm_judge.py                     # 64 pairs, concurrency 1, 4, 16, endpoint latency 0 and 50 ms
    python benchmarks/vlm_judge.py --pairs 128 --concurrency 1 2 4 8 16 32 --latency-ms 0 200 --repeats 5

One generated scene (`highway_scene`, S = 32 samples of random constant accelerations and yaw rates rolled out by
the generator's dynamics model) and `--pairs` distinct pairs of its samples; `gendrive.testing_chat.ChatServer`
(a real stdlib HTTP server on 127.0.0.1, in this process) answers every request after `--latency-ms` with a
verdict decided from the request's waypoints. Per (latency, concurrency), `--repeats` times: a fresh cache, one
`judge()` call; its pictures are drawn before the first request goes out (`render_s`), requests/s is measured from
the first request's arrival to the end of the call (best and median over the repeats: the machine is shared). Then
the same pairs again on the same cache: the requests it made (0 expected), its wall time (drawing the pictures
again, to form the requests' keys, and reading the cache) and whether the labels are identical. Machine facts
(lscpu model, load averages before and after) go with the figures. Writes `benchmarks/results/vlm_judge.json`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import threading
import time
from itertools import combinations
from pathlib import Path

import numpy as np
import torch

from gendrive.features import SMALL
from gendrive.prefs.judges import PairToJudge, make_judge
from gendrive.prefs.scene import GeneratedScene
from gendrive.testing import highway_scene
from gendrive.testing_chat import ChatServer, Reply, user_text
from gendrive.train.preference_store import PairRow

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_facts import cpu_facts  # the benchmarks' machine-facts helper

RESULTS = Path(__file__).resolve().parent / "results"


def random_scene(samples: int = 32, seed: int = 0) -> GeneratedScene:
    """A generated scene of the highway scenario: S samples of random constant actions of every agent."""
    scenario = highway_scene()
    f, step = SMALL, scenario.current_index
    rng = np.random.default_rng(seed)
    actions = np.zeros((samples, f.num_predicted, f.future_steps, 2))
    actions[..., 0] = rng.uniform(-3.0, 2.0, size=(samples, f.num_predicted, 1))  # [m/s^2]
    actions[..., 1] = rng.uniform(-0.08, 0.08, size=(samples, f.num_predicted, 1))  # [rad/s]
    return GeneratedScene.from_actions(scenario, step, actions, f)


def verdict(body: dict) -> str:
    """The endpoint's answer: the plan whose last waypoint has the larger x is better (more progress)."""
    text = user_text(body)
    ends = []
    for side in ("A", "B"):
        lines = [x for x in text.split(f"Scene {side}:\n")[1].splitlines() if x.startswith("t+")]
        ends.append(float(lines[-1].split("x=")[1].split(",")[0]))
    if abs(ends[0] - ends[1]) < 1.0:
        return "[A and B are equally good]"
    return "[A is better]" if ends[0] > ends[1] else "[B is better]"


def run_level(scene, pairs, latency: float, concurrency: int, image_size: int) -> dict:
    arrivals: list[float] = []
    lock = threading.Lock()

    def decide(body: dict) -> Reply:
        with lock:
            arrivals.append(time.perf_counter())
        return Reply(verdict(body), delay=latency)

    with tempfile.TemporaryDirectory() as cache, ChatServer(decide) as server:
        options = {"base_url": server.base_url, "model": "bench", "no_key": True, "cache_dir": cache}
        options.update(concurrency=concurrency, image_size=image_size, timeout=30.0)
        start = time.perf_counter()
        labels = make_judge("vlm", **options).judge(pairs)
        end = time.perf_counter()
        requests = server.count
        again_start = time.perf_counter()
        again = make_judge("vlm", **options).judge(pairs)
        again_s = time.perf_counter() - again_start
        rerun_requests = server.count - requests
    given = {v: sum(x.label == v for x in labels) for v in ("A", "B", "tie", "failed")}
    request_s = end - arrivals[0]
    return {
        "latency_ms": latency * 1000,
        "concurrency": concurrency,
        "pairs": len(pairs),
        "requests": requests,
        "wall_s": round(end - start, 4),
        "render_s": round(arrivals[0] - start, 4),
        "request_phase_s": round(request_s, 4),
        "requests_per_s": round(requests / request_s, 2),
        "labels": given,
        "rerun_requests": rerun_requests,
        "rerun_wall_s": round(again_s, 4),
        "rerun_identical_labels": again == labels,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=64)
    parser.add_argument("--concurrency", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--latency-ms", type=float, nargs="+", default=[0.0, 50.0])
    parser.add_argument("--image-size", type=int, default=512)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS / "vlm_judge.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    scene = random_scene()
    ab = list(combinations(range(scene.num_samples), 2))[: args.pairs]
    pairs = [
        PairToJudge(PairRow(i + 1, 1, a, b, 3.0, False, False, False, False, "judge", None), scene)
        for i, (a, b) in enumerate(ab)
    ]
    load_before = os.getloadavg()
    results = []
    for latency in args.latency_ms:
        for c in args.concurrency:
            runs = [run_level(scene, pairs, latency / 1000, c, args.image_size) for _ in range(args.repeats)]
            rates = [r["requests_per_s"] for r in runs]
            row = {**runs[-1], "requests_per_s": max(rates), "requests_per_s_median": statistics.median(rates)}
            row["rerun_requests"] = sum(r["rerun_requests"] for r in runs)
            row["rerun_identical_labels"] = all(r["rerun_identical_labels"] for r in runs)
            results.append(row)
            print(
                f"latency {latency:5.0f} ms, concurrency {c:3d}: {row['requests_per_s']:8.1f} requests/s (best), "
                f"{row['requests_per_s_median']:8.1f} (median) "
                f"({row['requests']} requests, pictures {row['render_s']:.2f} s); rerun: {row['rerun_requests']} "
                f"requests, {row['rerun_wall_s']:.2f} s, identical labels {row['rerun_identical_labels']}"
            )
    report = {
        "machine": {
            "cpu": cpu_facts()["model"],
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
        },
        "settings": {
            "pairs": args.pairs,
            "samples": scene.num_samples,
            "image_size": args.image_size,
            "repeats": args.repeats,
        },
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(f"load average before {load_before}, after {report['machine']['load_average_after']}; wrote {args.out}")


if __name__ == "__main__":
    main()
