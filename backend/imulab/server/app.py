"""The FastAPI application: API, websockets, the built frontend, and the access token."""

from __future__ import annotations

import hmac
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request, Response
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.types import ASGIApp, Receive, Scope, Send

from imulab import __version__
from imulab.server import (
    api,
    jobs_api,
    results_api,
    rig_api,
    streams,
    training_api,
    viser_proxy,
)
from imulab.server.errors import install_error_handlers
from imulab.server.settings import ServerSettings
from imulab.server.state import AppState

TOKEN_COOKIE = "imulab_token"
NOT_BUILT = """<!doctype html><title>imulab</title>
<p>The frontend is not built. Run <code>make run</code> (it builds <code>frontend/dist</code>);
the API is at <a href="/docs">/docs</a>.</p>"""


class TokenGuard:
    """Every HTTP request and websocket must carry the token (header, cookie or ?token=)."""

    def __init__(self, app: ASGIApp, token: str) -> None:
        self.app, self.token = app, token

    def _presented(self, scope: Scope) -> str | None:
        headers = {k.decode().lower(): v.decode() for k, v in scope.get("headers", [])}
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            return auth[7:]
        for part in headers.get("cookie", "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == TOKEN_COOKIE:
                return value
        for part in scope.get("query_string", b"").decode().split("&"):
            name, _, value = part.partition("=")
            if name == "token":
                return value
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        presented = self._presented(scope)
        if presented is not None and hmac.compare_digest(presented, self.token):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 4401})
            return
        response = JSONResponse({"detail": "missing or wrong access token"}, status_code=401)
        await response(scope, receive, send)


def create_app(settings: ServerSettings) -> FastAPI:
    """Build the app; the rig state lives from startup to shutdown."""
    settings.check_safe()

    lifespans = 0  # an ASGI host may run the lifespan again (test clients do): share one state

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        nonlocal lifespans
        if lifespans == 0:
            app.state.imulab = AppState(settings)
            if settings.connect_rig:
                app.state.imulab.connect(
                    settings.connect_rig, settings.sim_seed, settings.sim_speed
                )
        lifespans += 1
        try:
            yield
        finally:
            lifespans -= 1
            if lifespans == 0:
                app.state.imulab.close()

    app = FastAPI(title="imulab", version=__version__, lifespan=lifespan)
    install_error_handlers(app)
    app.include_router(rig_api.router)
    app.include_router(api.router)
    app.include_router(jobs_api.router)
    app.include_router(results_api.router)
    app.include_router(training_api.router)
    app.include_router(streams.router)
    app.include_router(viser_proxy.router)

    if settings.token:
        token = settings.token

        @app.middleware("http")
        async def remember_token(
            request: Request, call_next: Callable[[Request], Awaitable[Response]]
        ) -> Response:
            response = await call_next(request)
            if request.query_params.get("token") == token:
                response.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
            return response

        app.add_middleware(TokenGuard, token=token)

    dist = settings.frontend_dir
    if dist is not None and (dist / "index.html").is_file():
        app.mount("/", StaticFiles(directory=dist, html=True), name="frontend")
    else:

        @app.get("/", response_class=HTMLResponse, include_in_schema=False)
        def not_built() -> str:
            return NOT_BUILT

    return app
