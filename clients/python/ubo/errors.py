"""The exceptions of the ubo client.

Every error a call raises is a :class:`UboError`:

- :class:`ProblemError` -- the server answered with an error status. Its RFC 9457 problem body
  (``application/problem+json``) is decoded into ``type``, ``title``, ``status``, ``detail``,
  ``instance`` and ``errors`` (one :class:`FieldError` per invalid value, with a JSON pointer
  into the request). Subclasses by status (:class:`InvalidRequestError` for 422,
  :class:`NotFoundError`, :class:`ConflictError`, ...) are there for convenience: catching
  ``ProblemError`` catches them all.
- :class:`ConnectionFailed` (also a built-in :class:`ConnectionError`) -- no answer: the
  connection was refused or dropped, or the call timed out, after any retries.
- :class:`UnexpectedResponse` -- a successful status whose body is not what the API promises.

:class:`Collision` is not an error of the client: an objective function raises it to report
that the hand collided (see :meth:`ubo.Study.optimize`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Type

from .types import contact_count


class UboError(Exception):
    """Base class of every error the client raises."""


@dataclass(frozen=True)
class FieldError:
    """One thing wrong with a request: a JSON pointer (RFC 6901) into the request body, or the
    name of a query or path parameter, and what is wrong there."""

    pointer: str
    detail: str


class ProblemError(UboError):
    """The server answered with an error status (4xx or 5xx).

    The attributes come from the RFC 9457 problem body. A body that is not a problem (a proxy's
    error page, say) gives ``type`` ``"about:blank"``, the status's reason phrase as ``title``
    and the body's text as ``detail``.
    """

    type: str
    """A URI naming the kind of problem, relative to the API, e.g. ``/problems/outcome-conflict``."""
    title: str
    status: int
    detail: str
    instance: Optional[str]
    """The request path, as the server names it."""
    errors: List[FieldError]
    """For ``invalid-request`` (422): each invalid value, by JSON pointer."""
    body: Any
    """The raw body: the decoded JSON, or the text when it is not JSON."""
    method: str
    url: str
    retry_after: Optional[float]
    """Seconds from the ``Retry-After`` header, when the server sent one."""

    def __init__(
        self,
        *,
        type: str,
        title: str,
        status: int,
        detail: str,
        instance: Optional[str] = None,
        errors: Optional[List[FieldError]] = None,
        body: Any = None,
        method: str = "",
        url: str = "",
        retry_after: Optional[float] = None,
    ) -> None:
        self.type = type
        self.title = title
        self.status = status
        self.detail = detail
        self.instance = instance
        self.errors = list(errors or [])
        self.body = body
        self.method = method
        self.url = url
        self.retry_after = retry_after
        super().__init__(str(self))

    @property
    def kind(self) -> str:
        """The problem type's short name, the last segment of ``type``: ``outcome-conflict``,
        ``budget-exhausted``, ``invalid-request``, ``lease-expired``, ..."""
        return self.type.rstrip("/").rsplit("/", 1)[-1]

    def __str__(self) -> str:
        where = f"{self.method} {self.url}: " if self.method else ""
        text = f"{where}{self.status} {self.kind}: {self.detail}"
        for e in self.errors:
            text += f"; {e.pointer or '(request)'}: {e.detail}"
        return text

    def __reduce__(self) -> Any:
        return (_rebuild_problem, (type(self), self.__dict__.copy()))


def _rebuild_problem(cls: Type[ProblemError], state: Dict[str, Any]) -> ProblemError:
    return cls(**state)


class BadRequestError(ProblemError):
    """400: malformed JSON, or a malformed path or query parameter."""


class AuthenticationError(ProblemError):
    """401: no, unknown or revoked API token."""


class PermissionDeniedError(ProblemError):
    """403: the token's scope is too small, or the Host or Origin is refused."""


class NotFoundError(ProblemError):
    """404: no such study, trial, token or route."""


class ConflictError(ProblemError):
    """409: a different outcome was told before (``outcome-conflict``), the budget is spent
    (``budget-exhausted``), nothing is observed yet (``no-observations``), the lease ran out
    (``lease-expired``), ..."""


class InvalidRequestError(ProblemError):
    """422: well-formed JSON with unusable values; :attr:`errors` points at each."""


class ServiceUnavailableError(ProblemError):
    """503: an engine call took too long (``engine-timeout``), the call was not answered within
    the server's request time limit (``answer-timeout``) or the server is shutting down.
    Retry-safe calls are retried on it before it is raised."""


_BY_STATUS: Dict[int, Type[ProblemError]] = {
    400: BadRequestError,
    401: AuthenticationError,
    403: PermissionDeniedError,
    404: NotFoundError,
    409: ConflictError,
    422: InvalidRequestError,
    503: ServiceUnavailableError,
}


def problem_class(status: int) -> Type[ProblemError]:
    """The :class:`ProblemError` subclass raised for an HTTP status."""
    return _BY_STATUS.get(status, ProblemError)


class ConnectionFailed(UboError, ConnectionError):
    """The server did not answer: connection refused, reset or closed, or a timeout; raised
    after the retries a retry-safe call gets. The underlying ``httpx`` error is the
    ``__cause__``."""

    def __init__(self, message: str, *, method: str, url: str, attempts: int) -> None:
        super().__init__(message)
        self.method = method
        self.url = url
        self.attempts = attempts
        """How many times the request was sent."""


class UnexpectedResponse(UboError):
    """A successful answer whose body is not what the API promises (not JSON, a field
    missing)."""

    def __init__(self, message: str, *, status: int, body: str) -> None:
        super().__init__(message)
        self.status = status
        self.body = body


class Collision(Exception):
    """Raised by an objective function to report a collision with ``contacts`` links and palm
    in contact with the object (at least 0; 1 by default). :meth:`ubo.Study.optimize` and the
    lease context manager (:meth:`ubo.Trial.leased`) tell it as a collision outcome."""

    def __init__(self, contacts: int = 1) -> None:
        contacts = contact_count(contacts)
        super().__init__(f"collision with {contacts} contact(s)")
        self.contacts = contacts
