"""The client of one ubo server."""

from __future__ import annotations

import os
import time
from types import TracebackType
from typing import Any, Dict, List, Optional, Type

from ._http import Http
from .errors import ConnectionFailed, ProblemError
from .study import Study, _pages
from .types import TOKEN_SCOPES, CreatedToken, Parameters, Token, parameters_json

DEFAULT_URL = "http://127.0.0.1:8080"
"""The server's default address (``ubo serve`` listens on 127.0.0.1:8080)."""

URL_ENV = "UBO_URL"
"""The environment variable the server URL comes from when none is given."""

TOKEN_ENV = "UBO_TOKEN"
"""The environment variable the API token comes from when none is given."""

DEFAULT_TIMEOUT = 600.0
"""Seconds a call may take: a model-based ask with MCMC hyperparameters can take a while on a
loaded server (the Rust client's default too)."""


class Client:
    """A client of one ubo server.

    ``url`` defaults to ``$UBO_URL``, else ``http://127.0.0.1:8080``; ``token`` (sent as
    ``Authorization: Bearer``) to ``$UBO_TOKEN``, else none (a loopback server with no token
    is open). ``timeout`` bounds each request, in seconds.

    Retries: a retry-safe call is sent up to ``1 + retries`` times when it gets no answer
    (connection refused, reset or closed, connect timeout) or a 503, 408, 429, 500, 502 or
    504, waiting ``backoff * 2**n`` seconds (at most ``max_backoff``, times a random factor in
    [0.5, 1)) or the answer's ``Retry-After`` (up to 60 s) between tries. Retry-safe: every
    GET, predict, heartbeat, tell (fail and abandon are tells), ask with a ``client_id``, and
    revoke_token. Sent once: create_study, ask without ``client_id``, import_trial, delete and
    create_token. A read timeout is retried only for a tell of an outcome (not an abandon),
    which is also tried at least 9 times (unless ``retries`` is 0): see :mod:`ubo._http`.

    Errors: an error answer raises :class:`ubo.ProblemError` (subclasses by status), no answer
    :class:`ubo.ConnectionFailed`. Use it as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        url: Optional[str] = None,
        token: Optional[str] = None,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        retries: int = 3,
        backoff: float = 0.25,
        max_backoff: float = 10.0,
    ) -> None:
        url = url or os.environ.get(URL_ENV, "").strip() or DEFAULT_URL
        if not url.startswith(("http://", "https://")):
            raise ValueError(f"a server URL starts with http:// or https://, got {url!r}")
        if token is None:
            token = os.environ.get(TOKEN_ENV, "").strip() or None
        self.url = url.rstrip("/")
        self._http = Http(
            self.url, token=token, timeout=timeout, retries=retries, backoff=backoff, max_backoff=max_backoff
        )
        self.has_token = bool(token)

    def __repr__(self) -> str:
        return f"Client(url={self.url!r}, token={'set' if self.has_token else 'none'})"

    def close(self) -> None:
        """Closes the connection pool; the client cannot be used afterwards."""
        self._http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(
        self,
        exc_type: Optional[Type[BaseException]],
        exc: Optional[BaseException],
        tb: Optional[TracebackType],
    ) -> None:
        self.close()

    # Operations.

    def health(self) -> Dict[str, Any]:
        """``GET /healthz``: ``{"status": "ok"}`` when the server and its database answer."""
        result: Dict[str, Any] = self._http.json("GET", "/healthz", retry_safe=True)
        return result

    def wait_healthy(self, timeout: float = 30.0, interval: float = 0.05) -> None:
        """Waits until ``/healthz`` answers, for at most ``timeout`` seconds; raises the last
        error then."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                self._http.request("GET", "/healthz", retry_safe=False).close()
                return
            except (ConnectionFailed, ProblemError):
                if time.monotonic() >= deadline:
                    raise
                time.sleep(interval)

    def metrics(self) -> str:
        """``GET /metrics``: the Prometheus text."""
        return self._http.request("GET", "/metrics", retry_safe=True).text

    def openapi(self) -> Dict[str, Any]:
        """``GET /openapi.json``: the API's OpenAPI document."""
        result: Dict[str, Any] = self._http.json("GET", "/openapi.json", retry_safe=True)
        return result

    # Studies.

    def create_study(self, name: str, parameters: Parameters, **settings: Any) -> Study:
        """Creates a study over ``parameters`` (1 to 16; a list of :class:`ubo.Parameter` or
        ``{"name", "low", "high"}`` dicts, or ``{"x": (low, high), ...}``).

        ``settings`` are the other fields of the API's ``StudyCreate``, sent as JSON as given:
        ``strategy`` (``"ubo"`` or ``"bo"``), ``budget``, ``initial_design``, ``input_noise``,
        ``sigma_point_k``, ``sigma_points``, ``lease_seconds``, ``collision_penalty``,
        ``observation_noise``, ``hyperparameters``, ``min_separation``, ``stagnation_jump``,
        ``prior_mean_depth``, ``seed``, ``metadata``. Unknown or invalid ones raise :class:`ubo.InvalidRequestError`.
        Not retried.
        """
        body: Dict[str, Any] = {"name": name, "parameters": parameters_json(parameters)}
        body.update(settings)
        return Study(self._http, self._http.json("POST", "/v1/studies", json_body=body, retry_safe=False))

    def study(self, study_id: int) -> Study:
        """The study ``study_id``; :class:`ubo.NotFoundError` when there is none."""
        return Study(self._http, self._http.json("GET", f"/v1/studies/{study_id}", retry_safe=True))

    def studies(self) -> List[Study]:
        """Every study, in creation order (all pages)."""
        return [Study(self._http, raw) for raw in _pages(self._http, "/v1/studies")]

    # Tokens (admin scope).

    def create_token(self, name: str, scope: str) -> CreatedToken:
        """Makes an API token of ``scope`` (``read``, ``write`` or ``admin``); its secret is in
        this answer only. Not retried."""
        if scope not in TOKEN_SCOPES:
            raise ValueError(f"scope must be one of {', '.join(TOKEN_SCOPES)}, got {scope!r}")
        raw = self._http.json("POST", "/v1/tokens", json_body={"name": name, "scope": scope}, retry_safe=False)
        return CreatedToken.from_json(raw)

    def tokens(self) -> List[Token]:
        """Every token, revoked ones included (never their secrets)."""
        return [Token.from_json(t) for t in self._http.json("GET", "/v1/tokens", retry_safe=True)]

    def revoke_token(self, token_id: int) -> Token:
        """Revokes a token: calls with it answer 401 from now on. Retried: revoking a revoked
        token answers with it unchanged."""
        return Token.from_json(self._http.json("DELETE", f"/v1/tokens/{token_id}", retry_safe=True))
