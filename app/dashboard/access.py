"""Who may drive the dashboard: its own page only (Origin check), holding this run's token.

A browser lets any web page open a WebSocket to ``ws://127.0.0.1:PORT``; only the ``Origin``
header says which site asked. viser accepts every handshake, so a page on another site could
receive the scene and press the dashboard's buttons (cross-site WebSocket hijacking). Here the
handshake is refused with HTTP 403 unless

- its ``Origin`` is the dashboard's own: ``http://127.0.0.1:PORT``, ``http://localhost:PORT``
  or ``http://HOST:PORT`` for the host given with ``--host`` (PORT: the port the connection
  really arrived on, so a dashboard that moved to the next free port still knows itself); and
- its path carries this run's token (``/TOKEN``), a random secret printed only in the URL on the
  terminal (as Jupyter does): another user's process on the same machine can reach the port
  but not guess the token, and cannot read it from a page it cannot load.

The page itself is served at ``/TOKEN/`` (viser's client derives its WebSocket address from the
page's path); ``/`` without the token answers 403 with a line saying which URL to open. viser's
other static files are served as before.

The hook. viser 1.1.1 builds its ``websockets`` server inside a closure and exposes no hook for the
handshake; websockets' documented one is the ``process_request`` argument of
``websockets.asyncio.server.serve``. :func:`guarded_serve` wraps that function for the duration
of the viser server's start (one place; nothing else is patched), chaining viser's own
``process_request`` after the check. ``tests/test_dashboard.py`` fails if viser stops starting its
server through it (the cross-origin handshake would then be accepted).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hmac
import http
import secrets
import threading
from typing import Callable, Iterator

LOOPBACK_NAMES = ("127.0.0.1", "localhost")

_patch_lock = threading.Lock()


def new_token() -> str:
    """A fresh per-run secret (128 bits, URL-safe)."""
    return secrets.token_urlsafe(16)


def own_origins(host: str, port: int) -> frozenset[str]:
    """The origins of the dashboard's own page on ``port``."""
    names = set(LOOPBACK_NAMES)
    if host and host not in ("0.0.0.0", "::"):
        names.add(f"[{host}]" if ":" in host and not host.startswith("[") else host)
    return frozenset(f"http://{name}:{port}" for name in names)


@dataclasses.dataclass
class AccessPolicy:
    """The check applied to each HTTP request before viser sees it; ``refused`` counts refusals."""

    host: str
    token: str | None
    refused: int = 0
    checked: int = 0

    def _token_ok(self, segment: str) -> bool:
        return self.token is None or hmac.compare_digest(segment.encode(), self.token.encode())

    def decide(self, path: str, headers, local_port: int) -> tuple[str | None, str | None]:
        """``(refusal, path for viser)``: a refusal text (403) or None and the path to serve."""
        self.checked += 1
        path_only, sep, query = path.partition("?")
        segments = path_only.split("/")
        first = segments[1] if len(segments) > 1 else ""
        if (headers.get("Upgrade") or "").lower() == "websocket":
            origin = headers.get("Origin")
            if origin not in own_origins(self.host, local_port):
                return f"polarstar dashboard: WebSocket from origin {origin!r} refused (only the dashboard's own page may connect)\n", None
            if self.token is not None and not (len(segments) == 2 and self._token_ok(first)):
                return "polarstar dashboard: WebSocket without this run's token refused\n", None
            return None, path
        if self.token is None:
            return None, path
        if self._token_ok(first):
            rest = "/" + "/".join(segments[2:])
            return None, rest + (sep + query if sep else "")
        if path_only in ("/", "/index.html", ""):
            return "polarstar dashboard: open the URL printed in the terminal (it carries this run's token)\n", None
        return None, path  # viser's other static files: public, as before


def guarded_process_request(policy: AccessPolicy, inner: Callable | None) -> Callable:
    """A websockets ``process_request`` applying ``policy``, then viser's own (``inner``)."""

    def process_request(connection, request):
        local = connection.local_address
        refusal, path = policy.decide(request.path, request.headers, int(local[1]) if local else -1)
        if refusal is not None:
            policy.refused += 1
            return connection.respond(http.HTTPStatus.FORBIDDEN, refusal)
        if path != request.path:
            request = dataclasses.replace(request, path=path)
        return inner(connection, request) if inner is not None else None

    return process_request


@contextlib.contextmanager
def guarded_serve(policy: AccessPolicy) -> Iterator[list[int]]:
    """While open, ``websockets.asyncio.server.serve`` servers get ``policy``'s check.

    Yields a list that counts the servers so guarded (the caller asserts one started: a viser that
    no longer starts its server through ``serve`` would otherwise run unguarded, silently).
    """
    import websockets.asyncio.server as ws_server

    started: list[int] = []
    with _patch_lock:
        original = ws_server.serve

        def serve(*args, process_request=None, **kwargs):
            started.append(1)
            return original(*args, process_request=guarded_process_request(policy, process_request), **kwargs)

        ws_server.serve = serve
        try:
            yield started
        finally:
            ws_server.serve = original
