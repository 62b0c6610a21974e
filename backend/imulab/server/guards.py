"""Who may talk to the server: the Host and Origin a request carries, and the access token.

Loopback does not protect a lab server from the operator's own browser: any web page it
opens can send requests to 127.0.0.1. Two checks close that door:

- **Host** (DNS rebinding): a page on `rebind.attacker.example` whose name is made to
  resolve to 127.0.0.1 sends `Host: rebind.attacker.example`. Only loopback names, the
  address the server binds to and names configured with `--allowed-host` are answered.
- **Origin** (cross-site requests): a page can POST a form or open a websocket to any
  address; the browser says where the page came from in `Origin`. State-changing requests
  and every websocket whose `Origin` is not this server's own are refused. Clients that are
  not browsers (scripts, curl) send no `Origin` and are not affected.

With a token (`TokenGuard`) every request also needs it, in the `Authorization` header or
the cookie the page gets; `/?token=…` sets that cookie and redirects to `/` so the token
does not stay in the address bar, the history or access logs.
"""

from __future__ import annotations

import hmac
import ipaddress
from collections.abc import Iterable
from urllib.parse import parse_qsl, urlencode, urlsplit

from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.types import ASGIApp, Receive, Scope, Send

TOKEN_COOKIE = "imulab_token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
LOOPBACK_NAMES = frozenset({"localhost"})
TOKEN_PAGE = """<!doctype html><title>imulab: access token needed</title>
<p>This imulab server needs its access token. Open <code>/?token=YOUR_TOKEN</code> once:
it sets a cookie and takes the token out of the address bar.</p>"""


def _headers(scope: Scope) -> dict[str, str]:
    """Request headers, lower-case names. Latin-1 never fails: HTTP headers are bytes, and a
    header in another encoding must be refused by the checks, not crash them."""
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}


async def refuse(scope: Scope, receive: Receive, send: Send, status: int, detail: str) -> None:
    """An HTTP error answer, for a websocket too (as its handshake's HTTP response, where the
    server can send one; otherwise the websocket is closed with 4000 + status)."""
    if scope["type"] == "websocket" and "websocket.http.response" not in scope.get(
        "extensions", {}
    ):
        await send({"type": "websocket.close", "code": 4000 + status, "reason": detail[:120]})
        return
    await JSONResponse({"detail": detail}, status_code=status)(scope, receive, send)


def host_name(host_header: str) -> str:
    """The name in a Host header or an Origin's netloc, without its port, lower case."""
    host = host_header.strip().lower()
    if host.startswith("["):  # an IPv6 literal: [::1]:8000
        return host[1 : host.find("]")] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def is_loopback_name(name: str) -> bool:
    """localhost, *.localhost (RFC 6761: never resolved by DNS), or a loopback address."""
    if name in LOOPBACK_NAMES or name.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


class HostOriginGuard:
    """Refuses requests whose Host is not one of this server's names (400), and
    state-changing requests and websockets from another site's page (403)."""

    def __init__(self, app: ASGIApp, allowed_hosts: Iterable[str] | None) -> None:
        """`allowed_hosts`: names besides loopback ones; None accepts any Host (a token-guarded
        server on a wildcard address, where the token is what protects it)."""
        self.app = app
        self.allowed = None if allowed_hosts is None else {h.lower() for h in allowed_hosts}

    def host_allowed(self, host: str) -> bool:
        name = host_name(host)
        return self.allowed is None or is_loopback_name(name) or name in self.allowed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = _headers(scope)
        host = headers.get("host", "")
        if not self.host_allowed(host):
            await refuse(
                scope,
                receive,
                send,
                400,
                f"this server does not answer to the host name {host_name(host)!r} (DNS "
                "rebinding?); start it with --allowed-host NAME to serve that name",
            )
            return
        origin = headers.get("origin")
        changes_state = scope["type"] == "websocket" or scope["method"] not in SAFE_METHODS
        if changes_state and origin is not None and not self._same_origin(origin, host):
            await refuse(
                scope,
                receive,
                send,
                403,
                f"cross-site request refused: a page from {origin[:100]} may not "
                f"{'open this websocket' if scope['type'] == 'websocket' else 'change'} "
                "this server's state; use the console this server serves",
            )
            return
        await self.app(scope, receive, send)

    @staticmethod
    def _same_origin(origin: str, host: str) -> bool:
        """Origin's host[:port] is the Host the request was sent to (a TLS proxy in front
        keeps the Host and changes only the scheme)."""
        parts = urlsplit(origin)
        return parts.scheme in ("http", "https") and parts.netloc.lower() == host.strip().lower()


class TokenGuard:
    """Every HTTP request and websocket must carry the token (Authorization: Bearer, or the
    cookie); `/?token=` is accepted on the page alone, which sets the cookie and redirects."""

    def __init__(self, app: ASGIApp, token: str) -> None:
        self.app = app
        self.token = token.encode()

    def _valid(self, presented: str | None) -> bool:
        # Bytes, not str: compare_digest refuses non-ASCII strings with a TypeError.
        return presented is not None and hmac.compare_digest(
            presented.encode("latin-1", "replace"), self.token
        )

    @staticmethod
    def _presented(headers: dict[str, str]) -> str | None:
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            return auth[7:].strip()
        for part in headers.get("cookie", "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == TOKEN_COOKIE:
                return value
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = _headers(scope)
        if self._valid(self._presented(headers)):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "http" and scope["path"] == "/" and scope["method"] == "GET":
            response = self._page_login(scope)
            await response(scope, receive, send)
            return
        await refuse(scope, receive, send, 401, "missing or wrong access token")

    def _page_login(self, scope: Scope) -> Response:
        """`/?token=…`: the cookie, and a redirect that takes the token out of the URL."""
        query = parse_qsl(scope.get("query_string", b"").decode("latin-1"))
        offered = next((v for k, v in query if k == "token"), None)
        if not self._valid(offered):
            return HTMLResponse(TOKEN_PAGE, status_code=401)
        rest = urlencode([(k, v) for k, v in query if k != "token"])
        response = RedirectResponse("/" + (f"?{rest}" if rest else ""), status_code=303)
        response.set_cookie(TOKEN_COOKIE, self.token.decode(), httponly=True, samesite="strict")
        return response
