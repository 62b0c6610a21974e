"""The server itself: is it up, and where its 3D view is."""

from __future__ import annotations

from fastapi import APIRouter, Request

from imulab.server.responses import Health, Viz
from imulab.server.routes.common import app_state

router = APIRouter(prefix="/api")


@router.get("/health")
def health() -> Health:
    return Health(status="ok")


@router.get("/viz")
def viz(request: Request) -> Viz:
    """The 3D view's page, relayed under the app (a remote browser gets it behind the
    token), and viser's own port (on this machine's loopback only)."""
    scene = app_state(request).scene
    if scene is None:
        return Viz(port=None, path=None)
    return Viz(port=scene.port, path="/viser/")
