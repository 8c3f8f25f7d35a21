"""A Python client of a master's device stream: connect, send samples, read forces.

    from app.device import DeviceClient

    with DeviceClient("http://127.0.0.1:8080", "default", "left", token) as dev:
        p, r = dev.hello["position"], dev.hello["wxyz"]   # the master's pose now
        dev.send([p[0] + 0.01, p[1], p[2]], r, jaw=0.3)   # one sample (stamped with t)
        period = dev.wait_period()                        # the next control period's reply
        period.force, period.state, period.tip_position, period.active

It speaks the protocol of ``/api/sessions/{id}/masters/{name}/device`` over a websocket
(``websockets``' threaded client) and imports nothing of the server: it runs wherever the
device is. Samples are sent from the caller's thread; replies are read by a thread of the
client, which keeps the latest (``latest``, ``force``), counts them and measures the round
trip of each sample from the reply that first echoes its ``t`` (``round_trips``, s).
``on_period(period)`` is called in that thread for every reply: the place to set a haptic
device's force.
"""

from __future__ import annotations

import json
import math
import socket
import ssl as ssl_module
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from urllib.parse import quote, urlsplit

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

ROUND_TRIPS_KEPT = 100_000


@dataclass(frozen=True)
class Period:
    """One control period's reply (SI units; force in master coordinates, tip in the world)."""

    t: float | None  # the t of the last sample applied (the client's clock)
    time: float  # simulated time (s)
    steps: int
    force: tuple[float, float, float]  # Gamma of eq. (7), N
    state: str  # disabled, aligning, following, clutched
    tip_position: tuple[float, float, float]
    tip_wxyz: tuple[float, float, float, float]
    jaw: float | None
    active: tuple[str, ...]  # constraints binding the robots' motion this period
    poses: int  # samples applied so far
    received: float  # time.perf_counter() at arrival
    master_position: tuple[float, float, float]  # the master pose this period used (from any input)
    master_wxyz: tuple[float, float, float, float]

    @property
    def force_n(self) -> float:
        return math.sqrt(sum(f * f for f in self.force))

    @classmethod
    def from_json(cls, d: dict, received: float) -> Period:
        return cls(d["t"], d["time"], d["steps"], tuple(d["force"]), d["state"], tuple(d["tip"]["position"]),
                   tuple(d["tip"]["wxyz"]), d["jaw"], tuple(d["active"]), d["poses"], received,
                   tuple(d["master"]["position"]), tuple(d["master"]["wxyz"]))


class DeviceError(RuntimeError):
    """The server refused the connection or closed it (the reason is in the message)."""


def device_url(base: str, session: str, master: str, token: str, rate: float | None = None) -> str:
    """The websocket URL of a master's device stream from the server's base URL (http or https)."""
    ws = base.rstrip("/").replace("https://", "wss://", 1).replace("http://", "ws://", 1)
    query = f"token={quote(token)}" + (f"&rate={rate:g}" if rate is not None else "")
    return f"{ws}/api/sessions/{quote(session)}/masters/{quote(master)}/device?{query}"


def _socket(url: str, timeout: float) -> socket.socket:
    """A TCP connection to the URL's host with Nagle's algorithm off (small messages leave at once)."""
    u = urlsplit(url)
    sock = socket.create_connection((u.hostname, u.port or (443 if u.scheme == "wss" else 80)), timeout=timeout)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


class DeviceClient:
    """One master's device stream (module docstring). ``base``: the server, e.g.
    ``http://127.0.0.1:8080``; ``rate``: replies a second (None: every control period);
    ``ssl``: an SSL context for https servers with their own certificate."""

    def __init__(self, base: str, session: str, master: str, token: str, rate: float | None = None,
                 on_period: Callable[[Period], None] | None = None, ssl: ssl_module.SSLContext | None = None,
                 timeout: float = 10.0):
        url = device_url(base, session, master, token, rate)
        self.on_period = on_period
        try:
            self._ws = connect(url, sock=_socket(url, timeout), ssl=ssl if url.startswith("wss") else None,
                               compression=None, proxy=None, open_timeout=timeout, ping_interval=None,
                               close_timeout=1.0, max_queue=None)
        except Exception as exc:  # noqa: BLE001 - a refused handshake names its status and body
            body = getattr(getattr(exc, "response", None), "body", b"") or b""
            raise DeviceError(f"cannot open {url.split('?')[0]}: {exc} {body.decode(errors='replace')}") from None
        self.hello: dict = json.loads(self._ws.recv(timeout))
        self.latest: Period | None = None
        self.periods = 0
        self.errors: deque[dict] = deque(maxlen=1000)
        self.round_trips: deque[float] = deque(maxlen=ROUND_TRIPS_KEPT)
        self.closed: tuple[int, str] | None = None
        self.sent = 0
        self._seen_t = -math.inf
        self._new = threading.Condition()
        self._thread = threading.Thread(target=self._read, name="device-client", daemon=True)
        self._thread.start()

    def __enter__(self) -> DeviceClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def force(self) -> tuple[float, float, float]:
        """The latest force of eq. (7) (N, master coordinates); zero before the first reply."""
        return self.latest.force if self.latest is not None else (0.0, 0.0, 0.0)

    def send(self, position: Sequence[float], wxyz: Sequence[float], jaw: float | None = None,
             clutch: bool | None = None, t: float | None = None) -> float:
        """One sample (m, unit quaternion, rad, pedal); returns its stamp ``t`` (default: now,
        ``time.perf_counter``, the clock ``round_trips`` are measured in)."""
        t = time.perf_counter() if t is None else t
        msg = {"position": [float(x) for x in position], "wxyz": [float(x) for x in wxyz], "t": t}
        if jaw is not None:
            msg["jaw"] = float(jaw)
        if clutch is not None:
            msg["clutch"] = bool(clutch)
        self.send_raw(json.dumps(msg))
        return t

    def send_raw(self, text: str) -> None:
        """Send one message as it is (the protocol's tests send bad ones)."""
        try:
            self._ws.send(text)
        except ConnectionClosed:
            raise DeviceError(f"the server closed the stream: {self.closed}") from None
        self.sent += 1

    def wait_period(self, after: int | None = None, timeout: float = 5.0) -> Period:
        """The first reply after reply number ``after`` (default: the ones received so far)."""
        n = self.periods if after is None else after
        with self._new:
            if not self._new.wait_for(lambda: self.periods > n or self.closed is not None, timeout):
                raise TimeoutError(f"no control period reply in {timeout} s")
        if self.periods <= n:
            raise DeviceError(f"the server closed the stream: {self.closed}")
        return self.latest

    def wait(self, predicate: Callable[[Period], bool], timeout: float = 5.0) -> Period:
        """The first reply for which ``predicate`` holds (TimeoutError after ``timeout`` s)."""
        end = time.monotonic() + timeout
        while True:
            p = self.wait_period(timeout=max(0.0, end - time.monotonic()))
            if predicate(p):
                return p

    def close(self) -> None:
        self._ws.close()
        self._thread.join(5.0)

    def _read(self) -> None:
        try:
            for text in self._ws:
                now = time.perf_counter()
                d = json.loads(text)
                kind = d.get("type")
                if kind == "period":
                    p = Period.from_json(d, now)
                    if p.t is not None and p.t > self._seen_t:
                        self._seen_t = p.t
                        self.round_trips.append(now - p.t)
                    with self._new:
                        self.latest = p
                        self.periods += 1
                        self._new.notify_all()
                    if self.on_period is not None:
                        self.on_period(p)
                elif kind == "error":
                    self.errors.append(d)
        except ConnectionClosed:
            pass
        finally:
            code, reason = self._ws.close_code, self._ws.close_reason
            with self._new:
                self.closed = (code if code is not None else 1006, reason or "")
                self._new.notify_all()
