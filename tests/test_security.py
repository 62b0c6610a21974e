"""The server attacked as an outside tester would: over real HTTP and websockets, against
`make run`'s default (loopback, no token) and a token-guarded server.

Cross-site pages (DNS rebinding, forged forms and websockets), device paths, non-finite and
huge numbers, oversized and slow uploads with a health probe beside them, and tokens where
they do not belong.
"""

from __future__ import annotations

import http.client
import io
import json
import socket
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import anyio
import pytest
import websockets.exceptions
from websockets.sync.client import connect as ws_connect

from imulab.calibration.fit import fit
from imulab.data.plans import PRESETS
from imulab.data.sweep_csv import CONTRACT_COLUMNS, write_rows
from imulab.server.app import create_app
from imulab.server.routes import uploads
from imulab.server.settings import ServerSettings

from .conftest import HUNG_S, local_client, run_sim_sweep, served_imulab

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("security")

EVIL = "https://evil.example"
UPLOAD_LIMIT_MB = 1


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, int]]:
    """`make run`'s default: 127.0.0.1, no token; a small upload limit to test it.
    Yields (URL, the server's process id)."""
    db = tmp_path_factory.mktemp("security") / "db.sqlite"
    args = ["--db", str(db), "--no-3d", "--max-upload-mb", str(UPLOAD_LIMIT_MB)]
    with served_imulab(*args) as (url, proc):
        yield url, proc.pid


@pytest.fixture(scope="module")
def loopback(served: tuple[str, int]) -> str:
    return served[0]


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    """A token-guarded server (the token from a file, as the docs say to pass it)."""
    folder = tmp_path_factory.mktemp("security-token")
    token_file = folder / "token"
    token_file.write_text("s3cret-token\n")
    args = ["--db", str(folder / "db.sqlite"), "--token-file", str(token_file)]
    with served_imulab(*args, "--viser-port", "0") as (url, _):
        yield url, "s3cret-token"


def call(
    url: str,
    method: str,
    path: str,
    body: bytes | str | None = None,
    headers: dict[str, str] | None = None,
) -> tuple[int, dict[str, str], bytes]:
    """One request on its own connection: (status, headers, body)."""
    host, port = url.removeprefix("http://").split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=60)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        response = conn.getresponse()
        return response.status, dict(response.getheaders()), response.read()
    finally:
        conn.close()


def post_json(url: str, path: str, text: str, **headers: str) -> tuple[int, Any]:
    status, _, body = call(url, "POST", path, text, {"Content-Type": "application/json", **headers})
    return status, json.loads(body)  # every answer, a refusal included, is valid JSON


def ws_status(uri: str, **kwargs: Any) -> int:
    """The HTTP status a websocket handshake gets (101 when it opens)."""
    try:
        with ws_connect(uri, open_timeout=20, **kwargs):
            return 101
    except websockets.exceptions.InvalidStatus as refused:
        return refused.response.status_code


# --- cross-site pages ------------------------------------------------------------------
def test_a_dns_rebinding_page_is_not_answered(loopback: str) -> None:
    port = loopback.rsplit(":", 1)[1]
    status, _, body = call(loopback, "GET", "/api/rigs", headers={"Host": f"rebind.example:{port}"})
    assert status == 400 and b"rebind.example" in body
    for name in (f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}"):
        assert call(loopback, "GET", "/api/rigs", headers={"Host": name})[0] == 200, name


def test_a_page_from_another_site_cannot_change_anything(loopback: str) -> None:
    # a body-less route, forged with a content type a page may send without asking
    forged = {"Origin": EVIL, "Content-Type": "text/plain"}
    status, _, body = call(loopback, "POST", "/api/rig/disconnect", "x", forged)
    assert status == 403 and b"cross-site" in body
    port = loopback.rsplit(":", 1)[1]
    other_port = {"Origin": f"http://127.0.0.1:{int(port) + 1}"}  # another local web app
    assert call(loopback, "POST", "/api/rig/disconnect", headers=other_port)[0] == 403
    assert call(loopback, "POST", "/api/rig/disconnect", headers={"Origin": "null"})[0] == 403
    # the console this server serves, and clients that are not browsers (no Origin)
    assert call(loopback, "POST", "/api/rig/disconnect", headers={"Origin": loopback})[0] == 200
    assert call(loopback, "POST", "/api/rig/disconnect")[0] == 200
    # reading is not changing: a cross-site GET is answered (no CORS: the page cannot read it)
    assert call(loopback, "GET", "/api/health", headers={"Origin": EVIL})[0] == 200


def test_websockets_open_for_the_servers_own_pages_only(loopback: str) -> None:
    ws = loopback.replace("http", "ws")
    for path in ("/ws/live", "/ws/documents"):
        assert ws_status(ws + path, origin=EVIL) == 403, path
        assert ws_status(ws + path, origin=loopback) == 101, path
        assert ws_status(ws + path) == 101, path  # a script, not a page


def test_the_3d_views_relay_checks_the_origin_and_the_token(guarded: tuple[str, str]) -> None:
    url, token = guarded
    ws = url.replace("http", "ws") + "/viser"
    bearer = {"Authorization": f"Bearer {token}"}
    assert ws_status(ws) == 401  # as the docs say: 401 for a websocket as for any call
    assert ws_status(ws, origin=EVIL, additional_headers=bearer) == 403
    # SameSite cookies reach every port of a host: another local app rides the cookie
    cookie = {"Cookie": f"imulab_token={token}"}
    port = int(url.rsplit(":", 1)[1])
    assert ws_status(ws, origin=f"http://127.0.0.1:{port + 1}", additional_headers=cookie) == 403
    assert ws_status(ws, origin=url, additional_headers=cookie) == 101


# --- the rig's devices ----------------------------------------------------------------
@pytest.mark.parametrize("path", ["/dev/ptmx", "/etc/passwd", "/dev/null", "/no/such/port"])
def test_a_real_connect_opens_only_ports_the_server_offers(loopback: str, path: str) -> None:
    body = json.dumps({"kind": "real", "servo_port": path, "imu_port": path})
    status, answer = post_json(loopback, "/api/rig/connect", body)
    assert status == 422
    detail = answer["detail"]
    assert "is not a serial port this server offers" in detail and "GET /api/ports" in detail
    # the same words whether the path is a device, a file or nothing: nothing is told back
    assert "exist" not in detail and "permission" not in detail.lower()
    offered = json.loads(call(loopback, "GET", "/api/ports")[2])
    assert path not in {p["device"] for p in offered}


# --- numbers JSON should not carry ------------------------------------------------------
PLAN = {
    "name": "x",
    "q1": {"start_deg": 0, "stop_deg": 270, "step_deg": 90},
    "q2": {"start_deg": 0, "stop_deg": 300, "step_deg": 60},
    "samples_per_pose": 10,
}


def plan_with(field: str, value: str) -> str:
    """The plan check's body with `field` of q1 (or the plan) set to a literal JSON text."""
    q1 = {**PLAN["q1"], field: "VALUE"} if field in PLAN["q1"] else PLAN["q1"]  # type: ignore[dict-item]
    plan = {**PLAN, "q1": q1} if field in PLAN["q1"] else {**PLAN, field: "VALUE"}  # type: ignore[dict-item]
    return json.dumps({"plan": plan}).replace('"VALUE"', value)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("step_deg", "NaN"),
        ("stop_deg", "Infinity"),
        ("settle_s", "1e400"),  # Python's JSON reads it as infinity
        ("step_deg", "1e-320"),  # a plan of infinitely many poses
        ("stop_deg", "1e308"),
        ("start_deg", "-1e308"),
        ("name", json.dumps("n" * 1_000_000)),
    ],
)
def test_non_finite_and_huge_numbers_get_a_422_not_a_500(
    loopback: str, field: str, value: str
) -> None:
    status, answer = post_json(loopback, "/api/plans/check", plan_with(field, value))
    assert status == 422, (field, answer)
    assert len(json.dumps(answer)) < 5000  # a refused 1 MB field is not echoed back whole


def test_training_with_a_negative_seed_is_a_422(loopback: str) -> None:
    status, answer = post_json(loopback, "/api/runs/any/train", '{"seed": -1}')
    assert status == 422 and "seed" in json.dumps(answer)


def test_bad_sweep_csvs_get_a_422(loopback: str) -> None:
    header = ",".join(CONTRACT_COLUMNS) + "\n"
    row = "0,0,0,0,0,0,0,{ax},0,1,0,0,0,20,0,-40,\n"
    huge = header + row.format(ax="1e308") * 10
    status, _, body = call(loopback, "POST", "/api/fits", huge)
    assert status == 422 and b"column ax holds 1e308" in body
    # one field of half a megabyte: beyond Python csv's field limit, within the upload limit
    one_field = header + row.format(ax="1" * (UPLOAD_LIMIT_MB * 1024 * 1024 // 2))
    status, _, body = call(loopback, "POST", "/api/fits", one_field)
    assert status == 422 and b"not CSV" in body


# --- uploads ----------------------------------------------------------------------------
def test_an_oversized_upload_is_refused_before_it_is_read(loopback: str) -> None:
    declared = str(200 * 1024 * 1024)
    status, _, body = call(
        loopback, "POST", "/api/fits", b"", {"Content-Length": declared, "Expect": ""}
    )
    assert status == 413 and b"exceeds" in body


def test_a_streamed_upload_is_answered_413_at_the_limit(loopback: str) -> None:
    host, port = loopback.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=60) as sock:
        sock.sendall(
            b"POST /api/fits HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n"
        )
        chunk = b"0" * 65536
        sent = 0
        try:
            while sent < 50 * 1024 * 1024:  # 50 MB against a 1 MB limit
                sock.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
                sent += len(chunk)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server answered and closed: it will not read the rest
        answer = sock.recv(65536)
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]


def test_a_streamed_upload_is_read_no_further_than_its_limit(tmp_path: Path) -> None:
    """Memory stays flat: the app pulls at most the limit (and one chunk) of a 50 MB stream
    before it answers 413, counted at the ASGI interface itself."""
    limit = UPLOAD_LIMIT_MB * 1024 * 1024
    chunk = b"0" * 65536
    app = create_app(
        ServerSettings(database=tmp_path / "db.sqlite", viser_port=None, max_upload_bytes=limit)
    )
    pulled = 0
    answers: list[dict[str, Any]] = []

    async def receive() -> dict[str, Any]:
        nonlocal pulled
        more = pulled < 50 * 1024 * 1024
        pulled += len(chunk) if more else 0
        return {"type": "http.request", "body": chunk if more else b"", "more_body": more}

    async def send(message: dict[str, Any]) -> None:
        answers.append(message)

    scope = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": "POST",
        "scheme": "http",
        "path": "/api/fits",
        "raw_path": b"/api/fits",
        "query_string": b"",
        "root_path": "",
        "headers": [(b"host", b"127.0.0.1"), (b"transfer-encoding", b"chunked")],
        "client": ("127.0.0.1", 50000),
        "server": ("127.0.0.1", 8000),
    }
    with local_client(app):  # the app's lifespan: its state exists
        anyio.run(app, scope, receive, send)
    assert answers[0]["type"] == "http.response.start" and answers[0]["status"] == 413
    assert pulled <= limit + len(chunk), f"{pulled} bytes read of a {limit}-byte limit"


def test_the_server_answers_while_an_upload_is_slow_and_while_a_big_one_is_fitted(
    loopback: str, rig_config: Any
) -> None:
    csv = _sweep_csv(rig_config, copies=3)
    host, port = loopback.removeprefix("http://").split(":")
    # a slow client: half its body sent, then nothing for a while
    with socket.create_connection((host, int(port)), timeout=60) as slow:
        slow.sendall(
            b"POST /api/fits?method=seed HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            b"Content-Length: %d\r\n\r\n%s" % (len(csv), csv[: len(csv) // 2])
        )
        assert call(loopback, "GET", "/api/health")[0] == 200
        slow.sendall(csv[len(csv) // 2 :])
        assert _read_response(slow).startswith(b"HTTP/1.1 200")


def test_a_fit_runs_off_the_event_loop(
    tmp_path: Path, rig_config: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """While an uploaded sweep is being fitted (held in the fit by the test), the server
    answers other requests; released, the fit answers 200."""
    in_fit, release = threading.Event(), threading.Event()

    def held_fit(*args: Any, **kwargs: Any) -> Any:
        in_fit.set()
        assert release.wait(HUNG_S), "the test never let the fit go on"
        return fit(*args, **kwargs)

    monkeypatch.setattr(uploads, "fit", held_fit)
    csv = _sweep_csv(rig_config, copies=1)
    app = create_app(ServerSettings(database=tmp_path / "db.sqlite", viser_port=None))
    with local_client(app) as client, ThreadPoolExecutor(1) as pool:
        fitting = pool.submit(client.post, "/api/fits?method=seed", content=csv)
        assert in_fit.wait(HUNG_S)
        assert client.get("/api/health").status_code == 200  # the fit holds no event loop
        assert client.get("/api/runs").status_code == 200
        assert not fitting.done()
        release.set()
        assert fitting.result(HUNG_S).status_code == 200


# --- tokens where they do not belong ----------------------------------------------------
def test_the_token_is_taken_from_the_query_string_on_the_page_alone(
    guarded: tuple[str, str],
) -> None:
    url, token = guarded
    assert call(url, "GET", f"/api/health?token={token}")[0] == 401
    ws = url.replace("http", "ws")
    assert ws_status(f"{ws}/ws/live?token={token}") == 401
    status, headers, _ = call(url, "GET", f"/?token={token}")
    assert status == 303 and headers["location"] == "/"  # out of the address bar and logs
    cookie = headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=strict" in cookie
    value = cookie.split(";")[0]
    assert call(url, "GET", "/api/health", headers={"Cookie": value})[0] == 200
    status, _, page = call(url, "GET", "/")
    assert status == 401 and b"/?token=" in page  # a person is told what to do


def test_a_non_ascii_token_is_a_401_not_a_traceback(guarded: tuple[str, str]) -> None:
    url, _ = guarded
    host, port = url.removeprefix("http://").split(":")
    for header in (b"Authorization: Bearer \xc3\xa9t\xe9", b"Cookie: imulab_token=\xff\xfe"):
        with socket.create_connection((host, int(port)), timeout=30) as sock:
            sock.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n%s\r\n\r\n" % header)
            assert _read_response(sock).startswith(b"HTTP/1.1 401")


# --- helpers ----------------------------------------------------------------------------
def _sweep_csv(rig_config: Any, copies: int) -> bytes:
    """A quick simulated sweep repeated `copies` times (as more poses of the same part)."""
    _, data = run_sim_sweep(rig_config, PRESETS["quick"], seed=2)
    rows = data.rows()
    n_poses = int(data.pose.max()) + 1
    out = io.StringIO()
    every = [
        r._replace(pose=r.pose + k * n_poses if r.pose >= 0 else -1)
        for k in range(copies)
        for r in rows
    ]
    write_rows(out, every)
    return out.getvalue().encode()


def _read_response(sock: socket.socket) -> bytes:
    """A whole HTTP response (headers and a Content-Length body) from a raw socket."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        if not chunk:
            return data
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    length = next(
        (
            int(line.split(b":")[1])
            for line in head.split(b"\r\n")
            if line.lower().startswith(b"content-length")
        ),
        0,
    )
    while len(body) < length:
        chunk = sock.recv(65536)
        if not chunk:
            break
        body += chunk
    return head + b"\r\n\r\n" + body
