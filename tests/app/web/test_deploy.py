"""Deployment: behind a path-stripping reverse proxy with --root-path (a small proxy written
here, on loopback), and over TLS (--certfile/--keyfile, a self-signed certificate made here):
the landing page, the API, the docs, the consoles and every link work, websockets included.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import ipaddress
import ssl
import threading
import time
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from app.console import Console
from app.service.registry import Registry
from app.tools.bench_serve import ViserWsClient
from app.web.app import running
from app.web.consoles import COOKIE
from tests.polling import wait_for

from ..service.test_serve import run_cli

PREFIX = "/teleop"


class StrippingProxy:
    """An HTTP/1.1 reverse proxy on 127.0.0.1 that serves ``prefix`` and strips it before
    passing each request to the backend (one request per connection; websocket upgrades are
    piped both ways). Like nginx with ``proxy_set_header Host $host`` and X-Forwarded-For."""

    def __init__(self, backend_port: int, prefix: str = PREFIX):
        self.backend, self.prefix = backend_port, prefix.encode()
        self.loop = asyncio.new_event_loop()
        ready = threading.Event()
        threading.Thread(target=self._run, args=(ready,), daemon=True).start()
        ready.wait(10)

    def _run(self, ready):
        asyncio.set_event_loop(self.loop)
        self.server = self.loop.run_until_complete(asyncio.start_server(self._handle, "127.0.0.1", 0))
        self.port = self.server.sockets[0].getsockname()[1]
        ready.set()
        self.loop.run_forever()

    async def _handle(self, reader, writer):
        try:
            head = await reader.readuntil(b"\r\n\r\n")
            request, *headers = head[:-4].split(b"\r\n")
            method, target, version = request.split(b" ", 2)
            if not (target == self.prefix or target.startswith(self.prefix + b"/")
                    or target.startswith(self.prefix + b"?")):
                writer.write(b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
                return
            target = target[len(self.prefix):]
            target = b"/" + target if not target.startswith(b"/") else target
            upgrade = any(h.lower().startswith(b"upgrade:") for h in headers)
            headers = [h for h in headers if upgrade or not h.lower().startswith(b"connection:")]
            headers += [b"X-Forwarded-For: 127.0.0.1"] + ([] if upgrade else [b"Connection: close"])
            length = next((int(h.split(b":")[1]) for h in headers if h.lower().startswith(b"content-length:")), 0)
            body = await reader.readexactly(length) if length else b""
            up_r, up_w = await asyncio.open_connection("127.0.0.1", self.backend)
            up_w.write(b" ".join([method, target, version]) + b"\r\n" + b"\r\n".join(headers) + b"\r\n\r\n" + body)
            await asyncio.gather(self._pipe(up_r, writer), self._pipe(reader, up_w) if upgrade else asyncio.sleep(0))
            up_w.close()
        except (asyncio.IncompleteReadError, ConnectionError):
            pass
        finally:
            writer.close()

    @staticmethod
    async def _pipe(src, dst):
        try:
            while data := await src.read(65536):
                dst.write(data)
                await dst.drain()
        except ConnectionError:
            pass
        finally:
            if dst.can_write_eof():
                try:
                    dst.write_eof()
                except OSError:
                    pass

    def close(self):
        self.loop.call_soon_threadsafe(self.server.close)


def drag_moves_the_tool(live, ws: ViserWsClient) -> bool:
    assert wait_for(lambda: "TransformControlsMessage" in ws.types, timeout=20.0)
    gizmo = live.console.gizmos["left"].name
    p0 = np.array(live.state().master("left").position)
    tip0 = np.array(live.state().robot("psm_left").tip.position)
    ws.drag(gizmo, p0, phase="start")
    for k in range(1, 11):
        ws.drag(gizmo, p0 + [-0.002 * k, 0.0, 0.0])
        time.sleep(0.05)
    ws.drag(gizmo, p0 + [-0.02, 0.0, 0.0], phase="end")
    return wait_for(lambda: abs(live.state().robot("psm_left").tip.position[0] - (tip0[0] - 0.01)) < 1e-3, timeout=5.0)


@pytest.fixture(scope="module")
def consoles():
    reg = Registry(console_factory=Console)
    yield reg
    reg.close()


def test_everything_works_below_a_prefix_behind_a_path_stripping_proxy(consoles):
    with running(consoles, "127.0.0.1", 0, sessions_per_minute=1000, root_path=PREFIX) as srv:
        proxy = StrippingProxy(srv.port)
        base = f"http://127.0.0.1:{proxy.port}{PREFIX}"
        try:
            with httpx.Client(timeout=30.0) as c:
                landing = c.get(f"{base}/")
                assert landing.status_code == 200 and f'<base href="{PREFIX}/">' in landing.text
                assert c.get(f"{base}/static/style.css").status_code == 200  # the page's relative links
                docs = c.get(f"{base}/docs")
                assert docs.status_code == 200 and f"{PREFIX}/openapi.json" in docs.text
                assert f"{PREFIX}/docs-assets/swagger-ui-bundle.js" in docs.text
                assert c.get(f"{base}/openapi.json").json()["servers"] == [{"url": PREFIX}]
                scene = c.get(f"{base}/api/scenes").json()[0]
                assert scene["picture_url"].startswith(f"{PREFIX}/api/scenes/")
                assert c.get(f"http://127.0.0.1:{proxy.port}{scene['picture_url']}").status_code == 200
                body = c.post(f"{base}/api/sessions", json={"realtime": True}).json()
                sid = body["id"]
                assert body["console_url"] == f"{base}/console/{sid}/?token={body['token']}"
                assert body["watch_url"] == f"{base}/watch/{sid}/" and body["share_url"].startswith(f"{base}/d/")
                demo = c.get(f"{base}/demo/dvrk_peg_transfer?beta=0.9", follow_redirects=False)
                assert demo.status_code == 303 and demo.headers["location"].startswith(f"{PREFIX}/console/")
                page = c.get(body["console_url"])
                assert page.status_code == 200 and "<html" in page.text.lower()
                assert f"Path={PREFIX}/console/{sid}" in page.headers["set-cookie"]
                denied = httpx.get(f"{base}/console/{sid}/", timeout=10.0)
                assert denied.status_code == 403 and f'href="{PREFIX}/watch/{sid}/"' in denied.text
                assert c.get(body["watch_url"]).status_code == 200
                share = c.get(body["share_url"], follow_redirects=False)
                assert share.status_code == 303 and share.headers["location"].startswith(f"{PREFIX}/console/")
                # links opened on the server itself, with the prefix, work too (a proxy that keeps it)
                assert httpx.get(f"http://127.0.0.1:{srv.port}{PREFIX}/api/sessions/{sid}",
                                 timeout=10).status_code == 200
                ws = ViserWsClient(body["console_url"], headers={"Cookie": f"{COOKIE}={page.cookies[COOKIE]}"})
                try:
                    assert urlsplit(ws.url).path == f"{PREFIX}/console/{sid}"  # the socket, through the proxy
                    assert drag_moves_the_tool(consoles.peek(sid), ws)
                finally:
                    ws.close()
        finally:
            proxy.close()


def self_signed(tmp_path):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "127.0.0.1")])
    now = dt.datetime.now(dt.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), False)
            .sign(key, hashes.SHA256()))
    certfile, keyfile = tmp_path / "cert.pem", tmp_path / "key.pem"
    certfile.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    keyfile.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                          serialization.NoEncryption()))
    return str(certfile), str(keyfile)


def test_the_console_works_over_https_and_wss(consoles, tmp_path):
    certfile, keyfile = self_signed(tmp_path)
    trust = ssl.create_default_context(cafile=certfile)
    with running(consoles, "127.0.0.1", 0, sessions_per_minute=1000, certfile=certfile, keyfile=keyfile) as srv:
        base = f"https://127.0.0.1:{srv.port}"
        with httpx.Client(verify=trust, timeout=30.0) as c:
            body = c.post(f"{base}/api/sessions", json={"realtime": True}).json()
            assert body["console_url"].startswith(f"{base}/console/")
            page = c.get(body["console_url"])
            assert page.status_code == 200 and "Secure" in page.headers["set-cookie"]
            with pytest.raises(httpx.RemoteProtocolError):
                httpx.get(f"http://127.0.0.1:{srv.port}/", timeout=5.0)  # plain http is not served
            ws = ViserWsClient(body["console_url"], headers={"Cookie": f"{COOKIE}={page.cookies[COOKIE]}"}, ssl=trust)
            try:
                assert ws.url.startswith("wss://")
                assert drag_moves_the_tool(consoles.peek(body["id"]), ws)
            finally:
                ws.close()


def test_serve_with_an_unusable_certificate_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "cert.pem"
    bad.write_text("not a certificate")
    r = run_cli("serve", "--port", "0", "--certfile", str(bad), "--keyfile", str(bad))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert "cannot serve TLS with --certfile" in r.stderr
    r = run_cli("serve", "--port", "0", "--certfile", str(bad))
    assert r.returncode == 2 and "both --certfile and --keyfile" in r.stderr
