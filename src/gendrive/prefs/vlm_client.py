"""A client of OpenAI-compatible chat-completions endpoints (`POST {base_url}/chat/completions`) with an on-disk
cache, a timeout and retries with exponential back-off, for the `vlm` judge.

Cache: every answer is kept under `cache_dir/<k[:2]>/<k>.json`, k the SHA-256 of the full request body (model,
messages with their images, sampling settings) and of the `attempt` number (the judge's n-th try of the same
question after unreadable answers: each try is its own cache entry), written atomically; a cached request is never
sent again, so that a rerun costs nothing and gives the same answers. The endpoint's address and key are not part
of the key: the same model's answer is the same wherever it is served.

Retries: a timeout, a connection error, HTTP 429 or 5xx is retried up to `retries` times, after `backoff` x 2^i
seconds (i = 0, 1, ...); any other HTTP error ends the call at once. A call that fails raises `ChatError` with the
reason (the judge records it); nothing is cached for it. A 200 whose body is no chat completion is an answer with
a `problem` (cached like any answer: the judge treats it as an unreadable answer and asks again).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

#: HTTP statuses worth asking again
RETRY_STATUSES = frozenset({408, 429, 500, 502, 503, 504})


class ChatError(RuntimeError):
    """A chat-completions call that gave no answer (the reason is the message)."""


@dataclass(frozen=True)
class ChatReply:
    """One answer.

    Attributes:
        text: the first choice's message content.
        prompt_tokens, completion_tokens: the response's `usage` (0 when the server gives none).
        latency_s: wall time of the request that produced it [s] (the original one for a cached answer).
        tries: HTTP requests it took (1 without retries; that of the original call for a cached answer).
        cached: read from the cache (no request made).
        key: its cache key.
        problem: why the response is no chat completion ("" for one; then `text` is the start of the body).
    """

    text: str
    prompt_tokens: int
    completion_tokens: int
    latency_s: float
    tries: int
    cached: bool
    key: str
    problem: str = ""


def request_key(body: dict[str, Any], attempt: int) -> str:
    """The cache key of a request body and try number (SHA-256 of their canonical JSON)."""
    text = json.dumps({"body": body, "attempt": attempt}, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


class ChatClient:
    """Cached, retrying chat completions (module docstring). Thread-safe: one client serves a judge's threads.

    Args:
        base_url: the endpoint's base, e.g. `https://api.openai.com/v1` or `http://127.0.0.1:8000/v1`.
        api_key: sent as `Authorization: Bearer ...`; None sends no key (local servers).
        cache_dir: where answers are kept.
        timeout: per-request timeout [s] (connect, read, write, pool).
        retries: retries of a request after a timeout, connection error, 429 or 5xx.
        backoff: first back-off [s], doubled on each retry.
        connections: most simultaneous connections.
    """

    def __init__(
        self,
        base_url: str,
        api_key: str | None,
        cache_dir: str | Path,
        timeout: float = 60.0,
        retries: int = 3,
        backoff: float = 1.0,
        connections: int = 4,
    ) -> None:
        if not base_url.startswith(("http://", "https://")):
            raise ValueError(f"base_url must be an http(s) URL, got {base_url!r}")
        if timeout <= 0 or retries < 0 or backoff < 0 or connections < 1:
            raise ValueError(
                f"need timeout > 0, retries >= 0, backoff >= 0, connections >= 1; got {timeout}, {retries}, "
                f"{backoff}, {connections}"
            )
        self.url = base_url.rstrip("/") + "/chat/completions"
        self.cache_dir = Path(cache_dir).expanduser()
        self.retries, self.backoff = int(retries), float(backoff)
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        limits = httpx.Limits(max_connections=connections, max_keepalive_connections=connections)
        self._http = httpx.Client(headers=headers, timeout=httpx.Timeout(timeout), limits=limits)

    def close(self) -> None:
        self._http.close()

    def _cache_path(self, key: str) -> Path:
        return self.cache_dir / key[:2] / f"{key}.json"

    def cached(self, body: dict[str, Any], attempt: int = 0) -> ChatReply | None:
        """The cached answer to this request and try, or None."""
        return self._cached(request_key(body, attempt))

    def _cached(self, key: str) -> ChatReply | None:
        path = self._cache_path(key)
        try:
            entry = json.loads(path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            raise ChatError(f"{path}: unreadable cache entry ({exc}); delete it to ask again") from exc
        return ChatReply(**{**entry, "cached": True, "key": key})

    def complete(self, body: dict[str, Any], attempt: int = 0) -> ChatReply:
        """The answer to a chat-completions request body: from the cache, else from the endpoint (then cached).

        Raises:
            ChatError: no answer after the retries (the reason: timeout, connection error, HTTP status and body,
                or a response that is no chat completion).
        """
        key = request_key(body, attempt)
        reply = self._cached(key)
        if reply is not None:
            return reply
        response, latency, tries = self._post(body)
        text, usage, problem = _read_completion(response)
        reply = ChatReply(
            text=text,
            prompt_tokens=int(usage.get("prompt_tokens") or 0),
            completion_tokens=int(usage.get("completion_tokens") or 0),
            latency_s=latency,
            tries=tries,
            cached=False,
            key=key,
            problem=problem,
        )
        fields = ("text", "prompt_tokens", "completion_tokens", "latency_s", "tries", "problem")
        entry = {k: getattr(reply, k) for k in fields}
        _write_atomic(self._cache_path(key), json.dumps(entry, indent=1))
        return reply

    def _post(self, body: dict[str, Any]) -> tuple[httpx.Response, float, int]:
        """The endpoint's successful response, its latency [s] and the requests it took."""
        reason = ""
        for i in range(self.retries + 1):
            if i:
                time.sleep(self.backoff * 2 ** (i - 1))
            start = time.perf_counter()
            try:
                response = self._http.post(self.url, json=body)
            except httpx.TimeoutException as exc:
                reason = f"timed out after {self._http.timeout.read:g} s ({type(exc).__name__})"
                continue
            except httpx.TransportError as exc:
                reason = f"connection error: {type(exc).__name__}: {exc}"
                continue
            latency = time.perf_counter() - start
            if response.status_code == 200:
                return response, latency, i + 1
            reason = f"HTTP {response.status_code}: {response.text[:300]!r}"
            if response.status_code not in RETRY_STATUSES:
                raise ChatError(f"{self.url}: {reason}")
        raise ChatError(f"{self.url}: {reason} ({self.retries + 1} tries)")


def _read_completion(response: httpx.Response) -> tuple[str, dict[str, Any], str]:
    """The first choice's text, the usage and "" of a chat-completions response; else the start of the body, {} and
    what is wrong with it."""
    try:
        data = response.json()
        text = data["choices"][0]["message"]["content"]
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        return response.text[:300], {}, f"not a chat completion ({type(exc).__name__})"
    if not isinstance(text, str):
        return response.text[:300], {}, f"the answer's content is {type(text).__name__}, not text"
    usage = data.get("usage") if isinstance(data.get("usage"), dict) else {}
    return text, usage, ""


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)
