"""The FastAPI application: the API routes, the links people open, the consoles (relayed to
each session's viser server), the landing page and the offline API docs, over one Registry of
live sessions. Every page and link works below a prefix (uvicorn's ``root_path``)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from fastapi import FastAPI, Request
from fastapi.staticfiles import StaticFiles

from ..service.registry import Registry
from ..service.serve import ServerThread, bind_socket
from .camera import SessionCameras
from .consoles import router as consoles_router
from .deps import STATIC_DIR, TOKEN_HELP, prefix
from .device import router as device_router
from .errors import FiniteJSONResponse, install_error_handlers
from .limits import SESSIONS_PER_MINUTE, BodyLimit, RateLimit
from .links import router as links_router
from .recordings import router as recordings_router
from .remote import router as remote_router
from .robots import router as robots_router
from .routes import router as api_router


def create_app(registry: Registry, sessions_per_minute: int = SESSIONS_PER_MINUTE) -> FastAPI:
    """The FastAPI application over ``registry`` (the caller owns and closes the registry);
    each client address may open ``sessions_per_minute`` new sessions a minute."""
    app = FastAPI(title="vfi-teleop", default_response_class=FiniteJSONResponse, docs_url=None,
                  description="Teleoperation of surgical robots in constrained workspaces (vector field "
                  "inequalities). JSON in SI units (m, rad, N, s). " + TOKEN_HELP.capitalize() + " is needed to "
                  "change a session.")
    app.state.registry = registry
    app.state.new_sessions = RateLimit(sessions_per_minute, 60.0)
    app.state.cameras = SessionCameras()
    app.add_middleware(BodyLimit)
    install_error_handlers(app)
    app.include_router(api_router)
    app.include_router(robots_router)
    app.include_router(remote_router)
    app.include_router(recordings_router)
    app.include_router(links_router)
    app.include_router(consoles_router)
    app.include_router(device_router)
    if STATIC_DIR.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    _offline_docs(app)
    return app


def _offline_docs(app: FastAPI) -> None:
    """Swagger UI at /docs from the files the swagger-ui-bundle package ships (no CDN:
    the console must work without the internet)."""
    from fastapi.openapi.docs import get_swagger_ui_html
    from swagger_ui_bundle import swagger_ui_path

    app.mount("/docs-assets", StaticFiles(directory=swagger_ui_path), name="docs-assets")
    # the bundled Swagger UI (4.x) renders OpenAPI 3.0 documents, not 3.1 ones
    app.openapi_version = "3.0.3"

    @app.get("/docs", include_in_schema=False)
    def docs(request: Request):
        root = prefix(request)
        return get_swagger_ui_html(openapi_url=root + app.openapi_url, title="vfi-teleop API",
                                   swagger_js_url=f"{root}/docs-assets/swagger-ui-bundle.js",
                                   swagger_css_url=f"{root}/docs-assets/swagger-ui.css",
                                   swagger_favicon_url=f"{root}/static/favicon.svg"
                                   if (STATIC_DIR / "favicon.svg").exists()
                                   else f"{root}/docs-assets/favicon-32x32.png")


@contextlib.contextmanager
def running(registry: Registry, host: str = "127.0.0.1", port: int = 0, sessions_per_minute: int = SESSIONS_PER_MINUTE,
            **server: Any) -> Iterator[ServerThread]:
    """The API of ``registry`` served on (host, port) for the duration of a with block (tests,
    bench); ``server``: uvicorn options of ``ServerThread`` (root_path, certfile, keyfile)."""
    srv = ServerThread(create_app(registry, sessions_per_minute), bind_socket(host, port), **server).start()
    try:
        yield srv
    finally:
        srv.stop()
