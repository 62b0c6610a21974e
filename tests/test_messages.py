"""The websockets' messages (server/messages.py) keep the JSON the console's guards read
(frontend/src/messages.ts): which keys are left out when they have no value and which are
sent as null, and every run document as `summary` makes it."""

from __future__ import annotations

import json

from imulab.data.documents import PoseDone, RemountNeeded, RunStart, RunStop, summary
from imulab.data.states import ExitStatus
from imulab.server.messages import (
    DocumentMessage,
    FusedNote,
    FusedOrientation,
    FusionFlags,
    LiveBatch,
    LiveBatchHead,
    RobustFusedOrientation,
)
from imulab.server.openapi import schema

ORIENTATION = {
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "calibration": "cal-1",
    "note": None,
    "filter": "eskf",
    "sigma_deg": None,
}


def test_an_orientation_without_a_rig_comparison_has_no_error_but_a_null_note_and_sigma() -> None:
    sent = FusedOrientation.model_validate(ORIENTATION).as_json()
    assert "error_deg" not in sent and sent["note"] is None and sent["sigma_deg"] is None
    compared = FusedOrientation.model_validate({**ORIENTATION, "error_deg": 0.5}).as_json()
    assert compared["error_deg"] == 0.5
    assert FusedNote(note="no gyroscope").as_json() == {"note": "no gyroscope"}


def test_the_robust_filter_sends_a_free_heading_as_null() -> None:
    flags = FusionFlags(
        rest=True, gravity_used=True, field_used=False, field_disturbed=False, heading_free=True
    )
    robust = RobustFusedOrientation.model_validate(
        {
            **ORIENTATION,
            "filter": "robust",
            "sigma_deg": 1.5,
            "sigma_inclination_deg": 0.4,
            "sigma_heading_deg": None,
            "flags": flags,
        }
    )
    sent = robust.as_json()
    assert sent["sigma_heading_deg"] is None and sent["flags"]["heading_free"] is True
    assert "error_deg" not in sent


def test_a_live_batch_leaves_out_what_it_lacks_and_sends_a_missing_q_as_null() -> None:
    bare = LiveBatchHead(q=None, skipped=0, published=(1.0, 2.0)).as_json()
    assert bare == {"q": None, "skipped": 0, "published": (1.0, 2.0)}
    note = FusedNote(note="no magnetometer")
    full = LiveBatchHead(
        q=(10.0, 20.0),
        skipped=3,
        published=(1.0, 2.0),
        temp_c=25.0,
        fused=note,
        calibration="cal-1",
        calibrated=[[1.0, 0.0, 0.0, 0.1, 0.2, 0.3, None, None, None]],
    ).as_json()
    assert full["fused"] == {"note": "no magnetometer"}
    assert full["calibrated"] == [(1.0, 0.0, 0.0, 0.1, 0.2, 0.3, None, None, None)]
    keys = ["q", "skipped", "published", "temp_c", "fused", "calibration", "calibrated"]
    assert list(full) == keys  # the order the stream always sent them in


def test_every_run_document_is_sent_as_summary_makes_it() -> None:
    docs = [
        RunStart("r1", {"name": "quick"}, {"kind": "sim"}, 24, truth={"x": 1}),
        PoseDone("r1", 0, 0, (0.0, 0.0), (0.1, -0.1), 1, 24, []),
        RemountNeeded("r1", 1, "turn the box"),
        RunStop("r1", ExitStatus.SUCCESS, "done", 24),
    ]
    for doc in docs:
        data = summary(doc)
        sent = DocumentMessage.model_validate(data).as_json()
        assert sent == data and json.dumps(sent, sort_keys=True) == json.dumps(data, sort_keys=True)
    job = {"job_id": "opt-1", "run_id": None, "time": 1.0, "kind": "optimize_stop"}
    assert DocumentMessage.model_validate(job).as_json() == job  # a job without a run: null


def test_the_messages_are_in_the_schema_the_typescript_is_made_from() -> None:
    components = schema()["components"]["schemas"]
    for name in ("LiveBatch", "DocumentMessage", "FusedOrientation", "RobustFusedOrientation"):
        assert name in components
    batch = components["LiveBatch"]
    # optional keys (left out when absent) are not required and carry no default, which
    # openapi-typescript would read as "always there"
    assert set(batch["required"]) == {"q", "skipped", "published", "samples"}
    assert "default" not in batch["properties"]["temp_c"]
    assert LiveBatch.model_fields["samples"].is_required()
