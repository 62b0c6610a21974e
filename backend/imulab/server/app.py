"""The FastAPI application: API, websockets, the built frontend, behind the guards."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from imulab import __version__
from imulab.server import streams, viser_proxy
from imulab.server.errors import install_error_handlers
from imulab.server.guards import HostOriginGuard, TokenGuard
from imulab.server.routes import (
    calibrations,
    jobs,
    meta,
    plans,
    rig,
    ros,
    runs,
    sweeps,
    trainings,
    uploads,
)
from imulab.server.settings import ServerSettings
from imulab.server.state import AppState

NOT_BUILT = """<!doctype html><title>imulab</title>
<p>The frontend is not built. Run <code>make run</code> (it builds <code>frontend/dist</code>);
the API is at <a href="/docs">/docs</a>.</p>"""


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
    for routes in (meta, rig, plans, sweeps, runs, ros, uploads, calibrations, jobs, trainings):
        app.include_router(routes.router)
    app.include_router(streams.router)
    app.include_router(viser_proxy.router)

    # Middleware added last runs first: Host and Origin are checked before the token.
    if settings.token:
        app.add_middleware(TokenGuard, token=settings.token)
    app.add_middleware(HostOriginGuard, allowed_hosts=settings.host_policy())

    dist = settings.frontend_dir
    if dist is not None and (dist / "index.html").is_file():
        app.mount("/", StaticFiles(directory=dist, html=True), name="frontend")
    else:

        @app.get("/", response_class=HTMLResponse, include_in_schema=False)
        def not_built() -> str:
            return NOT_BUILT

    return app
