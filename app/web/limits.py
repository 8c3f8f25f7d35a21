"""Limits of the web server: request bodies of at most ``MAX_BODY`` bytes (413 past it), and a
budget of new sessions per client address and minute (429 past it).

The client address is the peer's, or, behind a reverse proxy on this machine, the one the
proxy names in ``X-Forwarded-For`` (uvicorn trusts those headers from 127.0.0.1 only).
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque

MAX_BODY = 1024 * 1024  # bytes: every API body is a small JSON object
SESSIONS_PER_MINUTE = 30
MAX_CLIENTS_TRACKED = 10_000


class BodyLimit:
    """ASGI middleware: a request whose body exceeds ``limit`` bytes gets 413 with the API's
    JSON error body, before the route sees any of it (checked on Content-Length, and on the
    bytes as they arrive for a chunked body)."""

    def __init__(self, app, limit: int = MAX_BODY):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.limit:
            return await self._too_large(send, int(length))
        chunks, size, more = [], 0, True
        while more:  # the body is small (or refused): read it here, then replay it
            msg = await receive()
            if msg["type"] != "http.request":
                return await self.app(scope, _replay([msg], receive), send)
            chunks.append(msg.get("body", b""))
            size += len(chunks[-1])
            more = msg.get("more_body", False)
            if size > self.limit:
                return await self._too_large(send, size, more)
        body = {"type": "http.request", "body": b"".join(chunks), "more_body": False}
        return await self.app(scope, _replay([body], receive), send)

    async def _too_large(self, send, size: int, partial: bool = False) -> None:
        what = f"more than {size}" if partial else str(size)
        body = json.dumps({"error": f"the request body ({what} bytes) is too large", "field": "body",
                           "allowed": f"at most {self.limit} bytes ({self.limit / 2**20:g} MiB)"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})


def _replay(messages: list[dict], receive):
    """``receive`` that first returns ``messages`` (the buffered body), then the real events
    (a streaming response waits on them for the client's disconnect)."""
    async def replayed():
        if messages:
            return messages.pop(0)
        return await receive()
    return replayed


class RateLimit:
    """At most ``budget`` events per ``window`` s per key (a sliding window)."""

    def __init__(self, budget: int = SESSIONS_PER_MINUTE, window: float = 60.0):
        self.budget, self.window = budget, window
        self._events: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def take(self, key: str) -> float | None:
        """Count one event for ``key``; None if allowed, else the seconds until one is."""
        now = time.monotonic()
        with self._lock:
            q = self._events.setdefault(key, deque())
            while q and now - q[0] >= self.window:
                q.popleft()
            if len(q) >= self.budget:
                return self.window - (now - q[0])
            q.append(now)
            if len(self._events) > MAX_CLIENTS_TRACKED:
                self._forget(now)
            return None

    def _forget(self, now: float) -> None:
        for key in [k for k, q in self._events.items() if not q or now - q[-1] >= self.window]:
            del self._events[key]


class TokenBucket:
    """``rate`` messages a second, in bursts of at most ``burst``: ``take`` says whether one more may pass."""

    def __init__(self, rate: float, burst: int):
        self.rate, self.burst = rate, burst
        self.tokens, self.t = float(burst), time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True
