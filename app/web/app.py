"""The FastAPI application: the API routes, the links people open, the landing page and the
offline API docs, over one Registry of live sessions."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from ..service.registry import Registry
from ..service.serve import ServerThread, bind_socket
from .deps import STATIC_DIR, TOKEN_HELP
from .errors import FiniteJSONResponse, install_error_handlers
from .links import router as links_router
from .routes import router as api_router


def create_app(registry: Registry) -> FastAPI:
    """The FastAPI application over ``registry`` (the caller owns and closes the registry)."""
    app = FastAPI(title="vfi-teleop", default_response_class=FiniteJSONResponse, docs_url=None,
                  description="Teleoperation of surgical robots in constrained workspaces (vector field "
                  "inequalities). JSON in SI units (m, rad, N, s). " + TOKEN_HELP.capitalize() + " is needed to "
                  "change a session.")
    app.state.registry = registry
    install_error_handlers(app)
    app.include_router(api_router)
    app.include_router(links_router)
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
    def docs():
        return get_swagger_ui_html(openapi_url=app.openapi_url, title="vfi-teleop API",
                                   swagger_js_url="/docs-assets/swagger-ui-bundle.js",
                                   swagger_css_url="/docs-assets/swagger-ui.css",
                                   swagger_favicon_url="/static/favicon.svg" if (STATIC_DIR / "favicon.svg").exists()
                                   else "/docs-assets/favicon-32x32.png")


@contextlib.contextmanager
def running(registry: Registry, host: str = "127.0.0.1", port: int = 0) -> Iterator[ServerThread]:
    """The API of ``registry`` served on (host, port) for the duration of a with block (tests, bench)."""
    srv = ServerThread(create_app(registry), bind_socket(host, port)).start()
    try:
        yield srv
    finally:
        srv.stop()
