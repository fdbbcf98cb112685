"""The `vlm` judge's prompt and the reading of its answer (Gen-Drive §III-D, "VLM-assisted reward labeling").

The paper asks GPT-4o which of two generated scenes of the same context is better, from two bird's-eye pictures and
the ego plans, for an answer of `[A is better]`, `[B is better]` or `[A and B are equally good]` (the format of its
project page's prompt). The paper prints no full prompt; the wording here is ours and follows what the paper says
the preference stands for: which scene aligns with human preferences given the current scene context, judged on
safety (collisions, staying on the road), the traffic rules, progress and comfort. One OpenAI-style chat request
per pair: a system message, then one user message of text parts (the legend of the pictures, both plans'
waypoints, the criteria, the answer format) and the two pictures as base64 `image_url` data URLs. Our sources have
no front camera image (the paper sends one); the prompt says so instead of sending one.

`parse_verdict` reads the answer: exactly one of the three phrases (repeated or not) gives the label; none, or
two different ones, is no answer (the judge asks again and finally records 'failed', never a guess).
"""

from __future__ import annotations

import base64
import hashlib
import re

import numpy as np

from gendrive.prefs.pair_view import HALF_SIZE, WAYPOINT_FIELDS

#: the three answers and their labels
VERDICTS = {"[A is better]": "A", "[B is better]": "B", "[A and B are equally good]": "tie"}

SYSTEM = (
    "You are an expert driving evaluator. You compare two possible futures of the same driving situation, "
    "scene A and scene B, and decide which planned behaviour of the ego vehicle better matches how a careful and "
    "competent human driver would drive."
)

LEGEND = (
    "Both scenes start from the same situation at the current time t. Each scene shows one candidate plan of the "
    "ego vehicle for the next 5 seconds together with how the other road users react to it.\n\n"
    f"Each scene comes as a bird's-eye-view image of {2 * HALF_SIZE:g} m x {2 * HALF_SIZE:g} m centred on the ego "
    "vehicle at time t, drawn in the ego vehicle's frame: the ego vehicle faces the right of the image (+x), +y "
    "points up (to the ego's left). The ego vehicle is the orange box and its planned trajectory the green line; the "
    "other agents are blue boxes and their future trajectories orange lines; lane centrelines are black dotted "
    "lines (the arrows on them show the driving direction); the drivable area is grey."
)

NO_CAMERA = (
    "No front-camera image is available for these scenes (the data has no camera images): judge from the "
    "bird's-eye views and the numbers."
)

CRITERIA = (
    "Evaluate the two ego plans on: safety (no collision with other agents, enough distance and time to the agents "
    "around), staying on the drivable area in a lane of the right direction, following the traffic rules, making "
    "reasonable progress along the road, and comfort (smooth changes of speed and steering)."
)

ANSWER = (
    "Give a short reason, then end your answer with exactly one of: [A is better], [B is better], "
    "[A and B are equally good]."
)

#: the prompt's fixed text (its hash goes into the judge's settings: another wording is another labeller)
PROMPT_TEXT = "\n".join([SYSTEM, LEGEND, NO_CAMERA, CRITERIA, ANSWER])
PROMPT_VERSION = hashlib.sha256(PROMPT_TEXT.encode()).hexdigest()[:12]

_VERDICT_RE = re.compile(r"\[\s*(A\s+is\s+better|B\s+is\s+better|A\s+and\s+B\s+are\s+equally\s+good)\s*\]", re.I)


def waypoints_text(waypoints: np.ndarray, interval: float) -> str:
    """(T_f, 5) waypoints (`pair_view.plan_waypoints`) as one line per waypoint, `t+0.5s: x=..., ...`."""
    names = WAYPOINT_FIELDS
    lines = []
    for k, row in enumerate(np.asarray(waypoints, dtype=np.float64)):
        values = ", ".join(
            f"{n}={v:.3f}" if n == "heading" else f"{n}={v:.2f}" for n, v in zip(names, row, strict=True)
        )
        lines.append(f"t+{(k + 1) * interval:.1f}s: {values}")
    return "\n".join(lines)


def data_url(png: bytes) -> str:
    """A PNG as a base64 `data:` URL (the chat-completions `image_url` form)."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def pair_messages(
    waypoints_a: np.ndarray, waypoints_b: np.ndarray, image_a: bytes, image_b: bytes, interval: float
) -> list[dict]:
    """The chat messages asking about one pair (module docstring).

    Args:
        waypoints_a, waypoints_b: (T_f, 5) each side's ego plan (`pair_view.plan_waypoints`).
        image_a, image_b: each side's PNG (`pair_view.render_pair_images`).
        interval: the waypoints' spacing [s] (0.5 s: 2 Hz).

    Returns:
        [system message, user message] in the OpenAI chat-completions format.
    """
    steps = len(waypoints_a)
    plans = (
        f"The ego plan of each scene as {steps} waypoints at {1 / interval:g} Hz ({interval:g} s apart, from "
        f"t+{interval:g}s to t+{steps * interval:g}s), each (x [m], y [m], heading [rad], vx [m/s], vy [m/s]) in the "
        "ego frame at t:\n\n"
        f"Scene A:\n{waypoints_text(waypoints_a, interval)}\n\nScene B:\n{waypoints_text(waypoints_b, interval)}"
    )
    user = [
        {"type": "text", "text": f"{LEGEND}\n\n{NO_CAMERA}\n\n{plans}"},
        {"type": "text", "text": "The bird's-eye view of scene A:"},
        {"type": "image_url", "image_url": {"url": data_url(image_a)}},
        {"type": "text", "text": "The bird's-eye view of scene B:"},
        {"type": "image_url", "image_url": {"url": data_url(image_b)}},
        {"type": "text", "text": f"{CRITERIA}\n\n{ANSWER}"},
    ]
    return [{"role": "system", "content": SYSTEM}, {"role": "user", "content": user}]


def parse_verdict(text: str) -> str | None:
    """The label of an answer ('A', 'B' or 'tie'), or None when it gives none or contradicts itself."""
    found = {" ".join(m.lower().split()) for m in _VERDICT_RE.findall(text or "")}
    if len(found) != 1:
        return None
    phrase = found.pop()
    return next(label for key, label in VERDICTS.items() if key[1:-1].lower() == phrase)
