"""Websockets: live IMU samples and run documents, each client at its own pace.

Each client polls the hubs on its own timer and gets what is new, decimated to its
requested rate; a slow client only skips samples, it never holds up acquisition.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from collections.abc import Callable, Sequence
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect

from imulab.server.messages import DocumentMessage, LiveBatchHead, Message, Reading
from imulab.server.state import AppState

router = APIRouter()
SEND_INTERVAL_S = 0.02  # 50 batches a second: a sample waits at most ~20 ms to be sent


def _state(ws: WebSocket) -> AppState:
    state: AppState = ws.app.state.imulab
    return state


async def _serve(
    ws: WebSocket, next_messages: Callable[[], Sequence[Message | str]], interval_s: float
) -> None:
    """Send what `next_messages` yields (messages, or JSON text) every interval until the
    client goes away."""

    async def sender() -> None:
        while True:
            await asyncio.sleep(interval_s)
            for message in next_messages():
                if isinstance(message, str):
                    await ws.send_text(message)
                else:
                    await ws.send_json(message.as_json())

    async def receiver() -> None:
        with contextlib.suppress(WebSocketDisconnect):
            while True:
                await ws.receive_text()

    await ws.accept()
    tasks = [asyncio.create_task(sender()), asyncio.create_task(receiver())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
                await task


@router.websocket("/ws/live")
async def live(ws: WebSocket, max_hz: Annotated[float, Query(gt=0, le=2000)] = 100.0) -> None:
    """Batches (server/messages.py's `LiveBatch`): the new samples' rows, the joint angles,
    how many were skipped, the fused orientation and the calibrated rows while a calibration
    is active."""
    state = _state(ws)
    hub = state.live
    cursor = hub.seq
    per_batch = max(1, round(max_hz * SEND_INTERVAL_S))

    def batch() -> list[str]:
        nonlocal cursor
        cursor, items, lost = hub.since(cursor)
        if not items:
            return []
        picked = items[:: max(1, len(items) // per_batch)]
        newest_c = items[-1].sample.temp_c
        fused = next((i.fused for i in reversed(items) if i.fused is not None), None)
        active = state.active_calibration
        calibrated: list[list[Reading]] | None = None  # each row validated as `Readings`
        if active is not None:
            raw = np.array(
                [[*i.sample.acc_g, *i.sample.gyro_dps, *i.sample.mag_uT] for i in picked]
            )
            temp = np.array([i.sample.temp_c for i in picked], dtype=float)
            acc, gyro, mag = active[1].apply(raw[:, :3], raw[:, 3:6], raw[:, 6:], temp)
            calibrated = [  # JSON has no NaN: a sensor the IMU lacks is null
                [v if math.isfinite(v) else None for v in row]
                for row in np.hstack([acc, gyro, mag]).tolist()
            ]
        message = LiveBatchHead(
            q=next((i.q_deg for i in reversed(items) if i.q_deg is not None), None),
            skipped=len(items) - len(picked) + lost,
            published=(items[0].published_s, items[-1].published_s),
            temp_c=newest_c if newest_c is not None and math.isfinite(newest_c) else None,
            fused=None if fused is None else fused.message,
            calibration=None if active is None else active[0],
            calibrated=calibrated,
        )
        # Each sample's row is encoded once (in the hub), not once per client.
        head = json.dumps(message.as_json())
        return [f'{head[:-1]}, "samples": [{", ".join(i.row_json for i in picked)}]}}']

    await _serve(ws, batch, SEND_INTERVAL_S)


@router.websocket("/ws/documents")
async def documents(ws: WebSocket) -> None:
    """Every run or job document (server/messages.py's `DocumentMessage`; a run's without
    its sample rows) as it is emitted."""
    hub = _state(ws).documents
    cursor = hub.seq

    def new_documents() -> list[DocumentMessage]:
        nonlocal cursor
        cursor, items, _ = hub.since(cursor)
        return items

    await _serve(ws, new_documents, SEND_INTERVAL_S * 2)
