"""`vlm`: a vision-language model judges pairs through any OpenAI-compatible chat-completions endpoint (§III-D).

Per pair, one request (`vlm_prompt.pair_messages`): both ego plans as 10 waypoints at 2 Hz and both sides as
bird's-eye pictures (`pair_view`), for an answer of `[A is better]`, `[B is better]` or `[A and B are equally
good]`. Requests go out on `concurrency` threads through one `vlm_client.ChatClient` (cache, timeout, retries with
back-off). An answer that `parse_verdict` cannot read, or a response that is no chat completion, is asked again
(`parse_retries` times, each try its own cache entry) and then recorded as 'failed' with the answer; a request
that fails (timeouts, errors, 5xx after the retries) is 'failed' with the reason; the other pairs are labelled all
the same. Each label's details hold the answer and, per try, the tokens of the response's `usage`, the latency
and the cost (`price_in` / `price_out` per 1,000 input / output tokens; 0 by default); a rerun reads everything
from the cache: no request, the same labels.

>>> judge = make_judge("vlm", base_url="http://127.0.0.1:8000/v1", model="qwen2-vl", no_key=True)  # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from gendrive.prefs.jobs import error_text
from gendrive.prefs.judges import Judge, PairToJudge, register_judge
from gendrive.prefs.pair_view import plan_waypoints, render_sample
from gendrive.prefs.vlm_client import ChatClient, ChatError, ChatReply
from gendrive.prefs.vlm_prompt import PROMPT_VERSION, pair_messages, parse_verdict
from gendrive.train.preference_store import Label


def default_cache_dir() -> Path:
    """`$XDG_CACHE_HOME/gendrive/vlm` (`~/.cache/gendrive/vlm`)."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser() / "gendrive" / "vlm"


@register_judge
class VlmJudge(Judge):
    """`vlm` (module docstring).

    Args:
        base_url: the endpoint's base URL (`.../v1`); requests go to `{base_url}/chat/completions`.
        model: the model name sent with each request.
        api_key_env: the environment variable holding the API key.
        no_key: send no key (local servers); otherwise a missing variable is an error.
        cache_dir: where answers are cached [`default_cache_dir()`; `gendrive prefs judge`: `STORE/vlm-cache`].
        concurrency: requests in flight at once.
        timeout: per-request timeout [s].
        retries: retries of a request after a timeout, connection error, 429 or 5xx.
        backoff: first back-off before a retry [s], doubled each time.
        parse_retries: new tries after an answer that gives none of the three verdicts.
        temperature, max_tokens: sampling settings sent with each request.
        image_size: side of the pictures [px].
        price_in, price_out: cost per 1,000 prompt / completion tokens (any currency), for the labels' details.
    """

    name = "vlm"

    def __init__(
        self,
        base_url: str,
        model: str,
        api_key_env: str = "OPENAI_API_KEY",
        no_key: bool = False,
        cache_dir: str | None = None,
        concurrency: int = 4,
        timeout: float = 60.0,
        retries: int = 3,
        backoff: float = 1.0,
        parse_retries: int = 2,
        temperature: float = 0.0,
        max_tokens: int = 400,
        image_size: int = 512,
        price_in: float = 0.0,
        price_out: float = 0.0,
    ) -> None:
        if not model:
            raise ValueError("the vlm judge needs a model name (option model=...)")
        if concurrency < 1 or parse_retries < 0 or max_tokens < 1 or price_in < 0 or price_out < 0:
            raise ValueError(
                "the vlm judge needs concurrency >= 1, parse_retries >= 0, max_tokens >= 1 and prices >= 0; got "
                f"{concurrency}, {parse_retries}, {max_tokens}, {price_in}, {price_out}"
            )
        key = None
        if not no_key:
            key = os.environ.get(api_key_env)
            if not key:
                raise ValueError(
                    f"the vlm judge's API key variable {api_key_env} is not set (set it, name another with "
                    "api_key_env=..., or pass no_key=true for a local server that takes none)"
                )
        self.model, self.concurrency, self.parse_retries = str(model), int(concurrency), int(parse_retries)
        self.temperature, self.max_tokens, self.image_size = float(temperature), int(max_tokens), int(image_size)
        self.price_in, self.price_out = float(price_in), float(price_out)
        self.cache_dir = Path(cache_dir).expanduser() if cache_dir else default_cache_dir()
        self.client = ChatClient(base_url, key, self.cache_dir, timeout, retries, backoff, self.concurrency)

    def settings(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "temperature": self.temperature,
            "max_tokens": self.max_tokens,
            "image_size": self.image_size,
            "parse_retries": self.parse_retries,
            "prompt": PROMPT_VERSION,
        }

    def request(self, pair: PairToJudge, images: dict[tuple[int, int, str], bytes]) -> dict[str, Any]:
        """The chat-completions body asking about one pair (`images`: PNGs by (scene id, sample, side))."""
        scene, a, b = pair.scene, pair.pair.a, pair.pair.b
        interval = scene.config.future_interval
        wa, wb = plan_waypoints(scene, a), plan_waypoints(scene, b)
        messages = pair_messages(wa, wb, images[scene.scene_id, a, "A"], images[scene.scene_id, b, "B"], interval)
        return {
            "model": self.model,
            "messages": messages,
            "temperature": self.temperature,
            "max_tokens": self.max_tokens,
        }

    def judge(self, pairs: Sequence[PairToJudge]) -> list[Label]:
        images: dict[tuple[int, int, str], bytes] = {}
        bodies: list[dict[str, Any] | Label] = []
        for p in pairs:  # pictures drawn here, once per (scene, sample, side); matplotlib stays on one thread
            try:
                for sample, side in ((p.pair.a, "A"), (p.pair.b, "B")):
                    k = (p.scene.scene_id, sample, side)
                    if k not in images:
                        images[k] = render_sample(p.scene, sample, side, self.image_size)
                bodies.append(self.request(p, images))
            except Exception as exc:
                reason = f"vlm: cannot draw or describe the pair: {error_text(exc)}"
                bodies.append(Label(p.pair.pair_id, "failed", reason))
        with ThreadPoolExecutor(self.concurrency) as pool:
            futures = [
                None if isinstance(body, Label) else pool.submit(self._ask, p.pair.pair_id, body)
                for p, body in zip(pairs, bodies, strict=True)
            ]
            return [body if f is None else f.result() for body, f in zip(bodies, futures, strict=True)]

    def _ask(self, pair_id: int, body: dict[str, Any]) -> Label:
        """One pair's label: tries until an answer reads as a verdict (module docstring)."""
        calls: list[dict[str, Any]] = []
        for attempt in range(self.parse_retries + 1):
            try:
                reply = self.client.complete(body, attempt)
            except ChatError as exc:
                return Label(pair_id, "failed", f"vlm: {exc}", self._details(calls))
            calls.append(self._call(reply))
            verdict = None if reply.problem else parse_verdict(reply.text)
            if verdict is not None:
                return Label(pair_id, verdict, "", {"answer": reply.text, **self._details(calls)})
        last = f"{reply.problem}: " if reply.problem else ""
        reason = f"vlm: no verdict in {len(calls)} answer(s); the last: {last}{reply.text[:200]!r}"
        return Label(pair_id, "failed", reason, {"answer": reply.text, **self._details(calls)})

    def _call(self, reply: ChatReply) -> dict[str, Any]:
        cost = (reply.prompt_tokens * self.price_in + reply.completion_tokens * self.price_out) / 1000.0
        return {
            "key": reply.key,
            "prompt_tokens": reply.prompt_tokens,
            "completion_tokens": reply.completion_tokens,
            "latency_s": reply.latency_s,
            "tries": reply.tries,
            "cost": cost,
        }

    def _details(self, calls: list[dict[str, Any]]) -> dict[str, Any]:
        """Per-call figures and their totals (the cached figures of the original calls on a rerun)."""
        return {
            "model": self.model,
            "calls": calls,
            "prompt_tokens": sum(c["prompt_tokens"] for c in calls),
            "completion_tokens": sum(c["completion_tokens"] for c in calls),
            "latency_s": sum(c["latency_s"] for c in calls),
            "cost": sum(c["cost"] for c in calls),
        }
