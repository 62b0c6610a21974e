"""What every route uses: the app's state, request bodies that refuse NaN, downloads."""

from __future__ import annotations

from fastapi import Request
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict

from imulab.rig.config import RigConfig
from imulab.server.state import AppState


class Body(BaseModel):
    """A request body: NaN and infinity are refused (422), as JSON itself would have them."""

    model_config = ConfigDict(allow_inf_nan=False)


def app_state(request: Request) -> AppState:
    state: AppState = request.app.state.imulab
    return state


def run_rig(state: AppState, run_id: str) -> RigConfig:
    """The rig config a run was recorded with (this server's for runs from before)."""
    return state.storage.run_config(run_id) or state.rig_config


def attachment(content: str, media_type: str, filename: str) -> Response:
    """A download: the browser saves `content` as `filename`."""
    return Response(
        content,
        media_type=media_type,
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )
