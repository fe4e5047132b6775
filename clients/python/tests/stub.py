"""A tiny scripted HTTP server (stdlib) for the retry tests: it answers each request with the
next scripted response and records what it was sent."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Dict, List, Optional, Tuple

Reply = Tuple[int, Dict[str, str], Any]
"""Status, headers, body (a JSON-able value, or a str sent as text)."""

STUDY: Dict[str, Any] = {
    "id": 1,
    "name": "stub",
    "parameters": [{"name": "x", "low": 0.0, "high": 1.0}],
    "settings": {"strategy": "ubo", "lease_seconds": 600},
    "metadata": {},
    "created_at": "2026-01-01T00:00:00.000Z",
    "progress": {"pending": 0, "completed": 0, "failed": 0, "abandoned": 0, "expired": 0, "total": 0, "asked": 0},
}

TRIAL: Dict[str, Any] = {
    "id": 1,
    "study_id": 1,
    "state": "pending",
    "origin": "initial_design",
    "parameters": {"x": 0.5},
    "unit": [0.5],
    "created_at": "2026-01-01T00:00:00.000Z",
    "lease_expires_at": "2026-01-01T00:10:00.000Z",
}

UNAVAILABLE: Reply = (
    503,
    {"Content-Type": "application/problem+json", "Retry-After": "0"},
    {"type": "/problems/engine-timeout", "title": "Engine call took too long", "status": 503, "detail": "slow"},
)


class Stub:
    """Serves ``replies`` in order (the last one again once they run out)."""

    def __init__(self, replies: List[Reply], port: int = 0) -> None:
        self.replies = list(replies)
        self.requests: List[Tuple[str, str, Optional[Any]]] = []
        self.headers: List[Dict[str, str]] = []
        self.delay = 0.0
        """Seconds each answer is held back."""
        stub = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: Any) -> None:
                pass

            def _reply(self) -> None:
                length = int(self.headers.get("Content-Length") or 0)
                raw = self.rfile.read(length) if length else b""
                stub.requests.append((self.command, self.path, json.loads(raw) if raw else None))
                stub.headers.append({k.lower(): v for k, v in self.headers.items()})
                time.sleep(stub.delay)
                status, headers, body = stub.replies.pop(0) if len(stub.replies) > 1 else stub.replies[0]
                data = body.encode() if isinstance(body, str) else json.dumps(body).encode()
                self.send_response(status)
                if "Content-Type" not in headers:
                    self.send_header("Content-Type", "text/plain" if isinstance(body, str) else "application/json")
                for k, v in headers.items():
                    self.send_header(k, v)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            do_GET = do_POST = do_DELETE = _reply

        class Server(ThreadingHTTPServer):
            def handle_error(self, request: Any, client_address: Any) -> None:
                pass  # a client that gave up (a timeout test) is no error here

        self.server = Server(("127.0.0.1", port), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)

    def __enter__(self) -> "Stub":
        self.thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.server.shutdown()
        self.server.server_close()
