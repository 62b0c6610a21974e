"""The 3D view through the app's own port.

viser serves its page and websocket on a port of its own, bound to 127.0.0.1 and without a
token. Here its page is served at /viser/ and its websocket (which the page opens at its own
URL, ws://host/viser) is relayed to the viser server, so a remote browser gets the 3D view
behind the app's token guard like every other call.
"""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path

import viser
import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi.responses import FileResponse
from starlette.websockets import WebSocketDisconnect, WebSocketState

from imulab.server.state import AppState

log = logging.getLogger(__name__)
router = APIRouter(include_in_schema=False)
PAGE = Path(viser.__file__).parent / "client" / "build" / "index.html"
MAX_MESSAGE_BYTES = 50 * 1024 * 1024  # viser's own limit
CLOSE_UNAVAILABLE = 1011
CLOSED = (WebSocketDisconnect, websockets.ConnectionClosed)


def _scene_port(state: AppState) -> int | None:
    return state.scene.port if state.scene is not None else None


@router.get("/viser/")
def viser_page(request: Request) -> FileResponse:
    if _scene_port(request.app.state.imulab) is None:
        raise HTTPException(404, "the 3D view is off (the server was started with no viser port)")
    return FileResponse(PAGE, media_type="text/html")


@router.websocket("/viser")
async def viser_socket(websocket: WebSocket) -> None:
    port = _scene_port(websocket.app.state.imulab)
    if port is None:
        await websocket.close(CLOSE_UNAVAILABLE, "the 3D view is off")
        return
    # The page offers "viser-v<version>"; viser refuses a client of another version.
    offered = websocket.headers.get("sec-websocket-protocol", "").split(",")
    protocols = [websockets.Subprotocol(p.strip()) for p in offered if "viser-v" in p]
    try:
        upstream = await websockets.connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=protocols or None,
            max_size=MAX_MESSAGE_BYTES,
            compression=None,
        )
    except OSError as exc:
        await websocket.close(CLOSE_UNAVAILABLE, f"the 3D view does not answer: {exc}")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    relays = [
        asyncio.ensure_future(_to_browser(upstream, websocket)),
        asyncio.ensure_future(_to_viser(websocket, upstream)),
    ]
    try:
        done, _ = await asyncio.wait(relays, return_when=asyncio.FIRST_COMPLETED)
        for relay in done:
            error = relay.exception()
            if error is not None and not isinstance(error, CLOSED):
                log.warning("the 3D view's relay stopped: %r", error)
    finally:
        for relay in relays:
            relay.cancel()
        await upstream.close()
        if websocket.client_state == WebSocketState.CONNECTED:
            await websocket.close()


async def _to_browser(upstream: websockets.ClientConnection, websocket: WebSocket) -> None:
    async for message in upstream:
        if isinstance(message, bytes):
            await websocket.send_bytes(message)
        else:
            await websocket.send_text(message)


async def _to_viser(websocket: WebSocket, upstream: websockets.ClientConnection) -> None:
    while True:
        message = await websocket.receive()
        if message["type"] == "websocket.disconnect":
            return
        data = message.get("bytes")
        await upstream.send(data if data is not None else message.get("text", ""))
