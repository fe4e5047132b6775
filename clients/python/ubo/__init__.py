"""Python client of ubo, the ask/tell unscented Bayesian optimisation server.

>>> import ubo
>>> with ubo.Client() as client:                       # $UBO_URL or http://127.0.0.1:8080
...     study = client.create_study("grasp", {"dx": (-40, 40), "dy": (-40, 40)}, budget=30)
...     best = study.optimize(lambda p: -(p["dx"] ** 2 + p["dy"] ** 2))
...     print(best.observed, best.unscented)

See :class:`Client` for retries and tokens, :class:`Study` and :class:`Trial` for the calls,
:mod:`ubo.errors` for the exceptions.
"""

from ._version import __version__
from .client import DEFAULT_URL, Client
from .errors import (
    AuthenticationError,
    BadRequestError,
    Collision,
    ConflictError,
    ConnectionFailed,
    FieldError,
    InvalidRequestError,
    NotFoundError,
    PermissionDeniedError,
    ProblemError,
    ServiceUnavailableError,
    UboError,
    UnexpectedResponse,
)
from ._lease import Lease
from .study import Study, Trial
from .types import (
    Best,
    CreatedToken,
    Incumbent,
    Outcome,
    Parameter,
    Prediction,
    Progress,
    Token,
)

__all__ = [
    "__version__",
    "DEFAULT_URL",
    "AuthenticationError",
    "BadRequestError",
    "Best",
    "Client",
    "Collision",
    "ConflictError",
    "ConnectionFailed",
    "CreatedToken",
    "FieldError",
    "Incumbent",
    "InvalidRequestError",
    "Lease",
    "NotFoundError",
    "Outcome",
    "Parameter",
    "PermissionDeniedError",
    "Prediction",
    "ProblemError",
    "Progress",
    "ServiceUnavailableError",
    "Study",
    "Token",
    "Trial",
    "UboError",
    "UnexpectedResponse",
]
