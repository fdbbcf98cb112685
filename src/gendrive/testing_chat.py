"""A real local HTTP server speaking the OpenAI chat-completions protocol, for the `vlm` judge's tests and benchmark.

`ChatServer(decide)` listens on 127.0.0.1 (a free port) in a thread (stdlib `http.server.ThreadingHTTPServer`),
answers `POST /v1/chat/completions` with what `decide(body)` returns for the parsed JSON request body (a `Reply`:
content, HTTP status, delay; a plain string is a 200 with that content), and records every request. The response
is a chat completion (`choices[0].message.content`, `usage` with prompt / completion token counts of about four
characters a token). With `api_key`, a request without `Authorization: Bearer <api_key>` gets a 401.

Library code never imports this module (tests/test_architecture.py).

>>> with ChatServer(lambda body: "[A is better]") as server:  # doctest: +SKIP
...     server.base_url
'http://127.0.0.1:41234/v1'
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass(frozen=True)
class Reply:
    """What the server answers to one request.

    Attributes:
        content: the assistant message's text (status 200), or the error body (other statuses).
        status: the HTTP status.
        delay: seconds to wait before answering (a slow or hanging endpoint).
        raw: a response body sent as is instead of a chat completion (e.g. garbage that is no JSON).
    """

    content: str = ""
    status: int = 200
    delay: float = 0.0
    raw: bytes | None = None


def user_text(body: dict[str, Any]) -> str:
    """All text parts of a request's messages, joined by newlines."""
    parts = []
    for message in body.get("messages", []):
        content = message.get("content")
        if isinstance(content, str):
            parts.append(content)
        else:
            parts += [p.get("text", "") for p in content or [] if p.get("type") == "text"]
    return "\n".join(parts)


def image_urls(body: dict[str, Any]) -> list[str]:
    """The `image_url` URLs of a request's messages, in order."""
    return [
        p["image_url"]["url"]
        for m in body.get("messages", [])
        if isinstance(m.get("content"), list)
        for p in m["content"]
        if p.get("type") == "image_url"
    ]


class ChatServer:
    """The server (module docstring); a context manager that starts and stops it.

    Attributes:
        requests: the parsed bodies of the chat-completions requests received, in arrival order.
        base_url: `http://127.0.0.1:<port>/v1`.
    """

    def __init__(self, decide: Callable[[dict[str, Any]], Reply | str], api_key: str | None = None) -> None:
        self.decide, self.api_key = decide, api_key
        self.requests: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self._httpd.daemon_threads = True
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="chat-server", daemon=True)

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self._httpd.server_address[1]}/v1"

    @property
    def count(self) -> int:
        """Chat-completions requests received so far."""
        with self._lock:
            return len(self.requests)

    def __enter__(self) -> ChatServer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join()

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"  # keep-alive, as real endpoints
            disable_nagle_algorithm = True  # headers and body are two writes: no 40 ms wait for a delayed ACK

            def log_message(self, *args) -> None:  # quiet
                pass

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length") or 0)
                data = self.rfile.read(length)
                if self.path.rstrip("/") != "/v1/chat/completions":
                    return self._send(404, json.dumps({"error": {"message": f"no route {self.path}"}}).encode())
                if server.api_key and self.headers.get("Authorization") != f"Bearer {server.api_key}":
                    return self._send(401, json.dumps({"error": {"message": "invalid api key"}}).encode())
                try:
                    body = json.loads(data)
                except ValueError:
                    return self._send(400, json.dumps({"error": {"message": "body is no JSON"}}).encode())
                with server._lock:
                    server.requests.append(body)
                try:
                    reply = server.decide(body)
                except Exception as exc:  # a broken `decide` is a 500 the test sees, not a dropped connection
                    reply = Reply(f"decide failed: {type(exc).__name__}: {exc}", status=500)
                reply = Reply(reply) if isinstance(reply, str) else reply
                if reply.delay:
                    time.sleep(reply.delay)
                if reply.raw is not None:
                    return self._send(reply.status, reply.raw)
                if reply.status != 200:
                    return self._send(reply.status, json.dumps({"error": {"message": reply.content}}).encode())
                prompt = len(json.dumps(body.get("messages", []))) // 4
                completion = max(1, len(reply.content) // 4)
                completion_body = {
                    "id": f"chatcmpl-{server.count}",
                    "object": "chat.completion",
                    "created": 0,
                    "model": body.get("model", ""),
                    "choices": [
                        {
                            "index": 0,
                            "message": {"role": "assistant", "content": reply.content},
                            "finish_reason": "stop",
                        }
                    ],
                    "usage": {
                        "prompt_tokens": prompt,
                        "completion_tokens": completion,
                        "total_tokens": prompt + completion,
                    },
                }
                self._send(200, json.dumps(completion_body).encode())

            def _send(self, status: int, payload: bytes) -> None:
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(payload)))
                    self.end_headers()
                    self.wfile.write(payload)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (its timeout)
                    pass

        return Handler
