"""HTTP for the client: one ``httpx.Client``, retries, and problem bodies turned into errors.

The retry rule: a call marked retry-safe is sent again, after an exponential backoff with
jitter, when the request got no answer because of a connection failure (refused, reset,
closed before the answer, a connect timeout) or when the server answered one of
:data:`RETRIED_STATUSES` (503: an engine call that took too long, a call not answered
within the server's request time limit, a server shutting down; 408, 429; 500, 502, 504: a
storage failure, a proxy in front of a server that restarts). A ``Retry-After`` (seconds or an HTTP date) replaces the backoff,
up to :data:`MAX_RETRY_AFTER`. A read timeout is not retried: the server may still be working
on the call, and the timeout is the caller's bound on how long it waits. Calls that are not
retry-safe are sent once.

A *patient* call (a tell: the result of an evaluation, which a failure would lose) is tried
at least :data:`PATIENT_RETRIES` more times (unless ``retries`` is 0), about half a minute with
the default backoff, read timeouts included: telling an outcome again is harmless (the server
answers with the trial unchanged).
"""

from __future__ import annotations

import email.utils
import json
import numbers
import random
import time
from datetime import datetime, timezone
from typing import Any, Dict, List, Mapping, Optional, Tuple

import httpx

from ._version import __version__
from .errors import ConnectionFailed, FieldError, ProblemError, UnexpectedResponse, problem_class

PROBLEM_CONTENT_TYPE = "application/problem+json"

RETRIED_STATUSES = frozenset({408, 429, 500, 502, 503, 504})
"""The answers after which a retry-safe call is sent again."""

PATIENT_RETRIES = 8
"""The fewest retries of a patient call (a tell) when the client's ``retries`` is not 0."""

MAX_RETRY_AFTER = 60.0
"""The longest wait a ``Retry-After`` header is honoured for, in seconds."""

KEEPALIVE_EXPIRY = 5.0
"""Seconds an idle connection is kept: below the server's header-read timeout (10 s by default),
after which it closes idle connections, so a request is not sent on a connection being closed."""

_RETRIED_TRANSPORT_ERRORS: Tuple[type, ...] = (
    httpx.ConnectError,
    httpx.ConnectTimeout,
    httpx.ReadError,
    httpx.WriteError,
    httpx.RemoteProtocolError,
)


REFUSED_STATUSES = frozenset({400, 404, 409, 413, 415, 422})
"""The answers by which the API refuses a request for what it says: sending it again cannot help."""


def refused(error: BaseException) -> bool:
    """Whether a call's failure is the API refusing the request itself (a malformed or invalid
    value, no such trial, a conflict), as opposed to no answer, a server failure, a proxy's
    error page or a token problem, which may pass."""
    return isinstance(error, ProblemError) and error.status in REFUSED_STATUSES


def parse_retry_after(value: Optional[str], now: Optional[datetime] = None) -> Optional[float]:
    """Seconds to wait from a ``Retry-After`` header: delay-seconds or an HTTP date; ``None``
    when absent or unreadable. Never negative."""
    if value is None:
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError, IndexError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    now = now or datetime.now(timezone.utc)
    return max(0.0, (when - now).total_seconds())


class Http:
    """One server's connection pool with the client's token, timeout and retry policy."""

    def __init__(
        self,
        base_url: str,
        *,
        token: Optional[str],
        timeout: float,
        retries: int,
        backoff: float,
        max_backoff: float,
    ) -> None:
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        if timeout <= 0:
            raise ValueError(f"timeout must be > 0 seconds, got {timeout}")
        self.base_url = base_url.rstrip("/")
        self.retries = retries
        self.backoff = backoff
        self.max_backoff = max_backoff
        headers = {"User-Agent": f"ubo-client-python/{__version__}", "Accept": "application/json"}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        self._client = httpx.Client(
            base_url=self.base_url,
            headers=headers,
            timeout=httpx.Timeout(timeout, connect=min(timeout, 10.0)),
            limits=httpx.Limits(keepalive_expiry=KEEPALIVE_EXPIRY),
        )

    def close(self) -> None:
        self._client.close()

    def delay(self, attempt: int) -> float:
        """The backoff before retry ``attempt`` (0 for the first retry): ``backoff * 2**attempt``
        capped at ``max_backoff``, times a random factor in [0.5, 1)."""
        return min(self.max_backoff, self.backoff * 2.0**attempt) * (0.5 + random.random() / 2)

    def request(
        self,
        method: str,
        path: str,
        *,
        json_body: Any = None,
        params: Optional[Mapping[str, Any]] = None,
        retry_safe: bool,
        patient: bool = False,
    ) -> httpx.Response:
        """Sends a request, retrying as the module says (``patient`` for tells); an error status
        raises :class:`ProblemError`, no answer :class:`ConnectionFailed`."""
        attempt = 0
        url = f"{self.base_url}{path}"
        content = None if json_body is None else encode_json(json_body)
        headers = None if content is None else {"Content-Type": "application/json"}
        retries = max(self.retries, PATIENT_RETRIES) if patient and self.retries > 0 else self.retries
        retried = _RETRIED_TRANSPORT_ERRORS + ((httpx.TimeoutException,) if patient else ())
        while True:
            try:
                response = self._client.request(
                    method, path, content=content, headers=headers, params=params
                )
            except httpx.TransportError as e:
                if retry_safe and attempt < retries and isinstance(e, retried):
                    time.sleep(self.delay(attempt))
                    attempt += 1
                    continue
                tries = f" after {attempt + 1} attempts" if attempt else ""
                raise ConnectionFailed(
                    f"{method} {url}: no answer{tries}: {type(e).__name__}: {e}",
                    method=method,
                    url=url,
                    attempts=attempt + 1,
                ) from e
            if response.status_code in RETRIED_STATUSES and retry_safe and attempt < retries:
                wait = parse_retry_after(response.headers.get("Retry-After"))
                response.close()
                time.sleep(min(wait, MAX_RETRY_AFTER) if wait is not None else self.delay(attempt))
                attempt += 1
                continue
            if response.status_code >= 400:
                raise problem(method, url, response)
            return response

    def json(
        self,
        method: str,
        path: str,
        *,
        json_body: Any = None,
        params: Optional[Mapping[str, Any]] = None,
        retry_safe: bool,
        patient: bool = False,
    ) -> Any:
        """As :meth:`request`, the answer's JSON body decoded."""
        response = self.request(
            method, path, json_body=json_body, params=params, retry_safe=retry_safe, patient=patient
        )
        try:
            return response.json()
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise UnexpectedResponse(
                f"{method} {self.base_url}{path}: {response.status_code} with a body that is not JSON: {e}",
                status=response.status_code,
                body=response.text,
            ) from e


def encode_json(body: Any) -> bytes:
    """A request body as JSON, as httpx encodes one (compact, UTF-8, no NaN or infinity), with
    numbers of other numeric types (numpy's ``float32``, ``int64``...) written as Python's: a
    robot's measurements and points often come as numpy scalars."""

    def plain(value: Any) -> Any:
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            return int(value)
        if isinstance(value, numbers.Real):
            return float(value)
        raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")

    text = json.dumps(body, default=plain, ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    return text.encode("utf-8")


def problem(method: str, url: str, response: httpx.Response) -> ProblemError:
    """The error of an error response: its problem body decoded, or a stand-in built from the
    status and text when the body is not a problem."""
    status = response.status_code
    retry_after = parse_retry_after(response.headers.get("Retry-After"))
    text = response.text
    body: Any = text
    try:
        body = response.json()
    except (json.JSONDecodeError, UnicodeDecodeError):
        pass
    cls = problem_class(status)
    if isinstance(body, dict) and isinstance(body.get("type"), str) and "title" in body:
        return cls(
            type=body["type"],
            title=str(body.get("title", "")),
            status=int(body.get("status", status)),
            detail=str(body.get("detail", "")),
            instance=body.get("instance"),
            errors=field_errors(body.get("errors")),
            body=body,
            method=method,
            url=url,
            retry_after=retry_after,
        )
    return cls(
        type="about:blank",
        title=response.reason_phrase or f"HTTP {status}",
        status=status,
        detail=text.strip() or response.reason_phrase or f"HTTP {status}",
        body=body,
        method=method,
        url=url,
        retry_after=retry_after,
    )


def field_errors(raw: Any) -> List[FieldError]:
    """The ``errors`` list of a problem body (absent when empty)."""
    if not isinstance(raw, list):
        return []
    out: List[FieldError] = []
    for item in raw:
        if isinstance(item, dict):
            out.append(FieldError(pointer=str(item.get("pointer", "")), detail=str(item.get("detail", ""))))
    return out


def query(**values: Any) -> Dict[str, Any]:
    """Query parameters without the ``None`` ones."""
    return {k: v for k, v in values.items() if v is not None}
