"""The API's values as dataclasses, each with ``from_json`` (the server's JSON, as in
``openapi/openapi.json``) and, where the client sends it, ``to_json``.

Parameters travel in the user's units, keyed by name; ``unit`` fields are the same point in the
unit cube, in the study's parameter order. Times are timezone-aware :class:`datetime` values
(UTC, the server's clock).
"""

from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

TRIAL_STATES = ("pending", "completed", "failed", "abandoned", "expired")
"""A trial's states: asked and not told; told a quality or collision (in the model); told failed
(left out of the model); abandoned (never modelled); its lease ran out before a tell."""

TOKEN_SCOPES = ("read", "write", "admin")
"""Token scopes, each including the ones before it: read (GETs and predict), write (also ask,
tell, heartbeat, import), admin (also create and delete studies, manage tokens)."""

Point = Dict[str, float]
"""Parameter values by name, in the user's units."""


_FRACTION = re.compile(r"\.(\d+)")


def parse_time(value: Optional[str]) -> Optional[datetime]:
    """An RFC 3339 time as the server writes it (``2026-01-02T03:04:05.678Z``), as an aware
    :class:`datetime`; ``None`` stays ``None``. Works on Python 3.9 (``Z``, any fraction)."""
    if value is None:
        return None
    text = value.strip()
    if text.endswith(("Z", "z")):
        text = text[:-1] + "+00:00"
    # Python < 3.11 takes exactly 3 or 6 fraction digits.
    text = _FRACTION.sub(lambda m: "." + (m.group(1) + "000000")[:6], text, count=1)
    parsed = datetime.fromisoformat(text)
    return parsed if parsed.tzinfo else parsed.replace(tzinfo=timezone.utc)


def _floats(raw: Mapping[str, Any]) -> Point:
    return {str(k): float(v) for k, v in raw.items()}


@dataclass(frozen=True)
class Parameter:
    """One named, bounded, continuous parameter, in the user's units (``low < high``)."""

    name: str
    low: float
    high: float

    def to_json(self) -> Dict[str, Any]:
        return {"name": self.name, "low": self.low, "high": self.high}

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> "Parameter":
        return cls(name=str(raw["name"]), low=float(raw["low"]), high=float(raw["high"]))


ParameterLike = Union[Parameter, Mapping[str, Any]]
Parameters = Union[Sequence[ParameterLike], Mapping[str, Tuple[float, float]]]
"""What :meth:`ubo.Client.create_study` takes: a list of :class:`Parameter` objects or of
``{"name", "low", "high"}`` dicts, or a dict ``{"x": (low, high), ...}`` (its order is the
study's parameter order)."""


def parameters_json(parameters: Parameters) -> List[Dict[str, Any]]:
    """The ``parameters`` of a study request from any :data:`Parameters` form."""
    if isinstance(parameters, Mapping):
        out = []
        for name, bounds in parameters.items():
            low, high = bounds
            out.append({"name": str(name), "low": float(low), "high": float(high)})
        return out
    result = []
    for p in parameters:
        if isinstance(p, Parameter):
            result.append(p.to_json())
        elif isinstance(p, Mapping):
            result.append(dict(p))
        else:
            raise TypeError(f"a parameter is a Parameter or a dict with name, low and high, got {p!r}")
    return result


@dataclass(frozen=True)
class Outcome:
    """The observed result of a trial: ``kind`` is ``quality`` (with ``value``), ``collision``
    (with ``contacts``), ``failed`` (with ``reason``) or ``abandoned``."""

    kind: str
    value: Optional[float] = None
    contacts: Optional[int] = None
    reason: Optional[str] = None

    @classmethod
    def quality(cls, value: float) -> "Outcome":
        """A measured quality, maximised as is; finite, within +-1e100. Any real number type
        will do (``float``, ``int``, numpy's ``float32`` or ``int64``...), not a ``bool``."""
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise TypeError(f"a quality is a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"a quality must be finite, got {value}")
        return cls("quality", value=value)

    @classmethod
    def collision(cls, contacts: int) -> "Outcome":
        """The hand collided; ``contacts`` links and palm intersected the object."""
        return cls("collision", contacts=contact_count(contacts))

    @classmethod
    def failed(cls, reason: str) -> "Outcome":
        """The parameters made the trial impossible to evaluate; left out of the model. The
        server takes reasons of up to 1000 characters; longer ones are cut here."""
        return cls("failed", reason=_cut(str(reason), 1000))

    @classmethod
    def abandoned(cls) -> "Outcome":
        """Given up for reasons unrelated to the parameters; never modelled."""
        return cls("abandoned")

    def to_json(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {"kind": self.kind}
        if self.kind == "quality":
            out["value"] = self.value
        elif self.kind == "collision":
            out["contacts"] = self.contacts
        elif self.kind == "failed":
            out["reason"] = self.reason
        return out

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> "Outcome":
        value = raw.get("value")
        contacts = raw.get("contacts")
        reason = raw.get("reason")
        return cls(
            kind=str(raw["kind"]),
            value=None if value is None else float(value),
            contacts=None if contacts is None else int(contacts),
            reason=None if reason is None else str(reason),
        )


def contact_count(contacts: Any) -> int:
    """``contacts`` as a Python ``int``: a whole number >= 0 of any integer type (``int``,
    numpy's ``int64``...), not a ``bool``."""
    if isinstance(contacts, bool) or not isinstance(contacts, numbers.Integral) or contacts < 0:
        raise ValueError(f"contacts must be a whole number >= 0, got {contacts!r}")
    return int(contacts)


def _cut(text: str, max_chars: int) -> str:
    """``text`` cut to at most ``max_chars`` characters (the server counts characters), the cut
    marked with "..."."""
    if len(text) <= max_chars:
        return text
    return text[: max_chars - 3] + "..."


@dataclass(frozen=True)
class Progress:
    """How far a study has come: trials by state, how many ask handed out, and the budget."""

    pending: int
    completed: int
    failed: int
    abandoned: int
    expired: int
    total: int
    """All trials, imported ones included."""
    asked: int
    """Trials created by ask (imported ones excluded)."""
    budget: Optional[int] = None
    budget_left: Optional[int] = None
    """Trials ask may still hand out; ``None`` without a budget."""

    @property
    def finished(self) -> bool:
        """True when the budget is spent and no trial is pending (never without a budget)."""
        return self.budget_left == 0 and self.pending == 0

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> "Progress":
        def opt(key: str) -> Optional[int]:
            v = raw.get(key)
            return None if v is None else int(v)

        return cls(
            pending=int(raw["pending"]),
            completed=int(raw["completed"]),
            failed=int(raw["failed"]),
            abandoned=int(raw["abandoned"]),
            expired=int(raw["expired"]),
            total=int(raw["total"]),
            asked=int(raw["asked"]),
            budget=opt("budget"),
            budget_left=opt("budget_left"),
        )


@dataclass(frozen=True)
class Incumbent:
    """An observed trial singled out as the current best.

    ``target`` is the trial's model target (its quality, or its penalised collision). ``value``
    is, for the observed incumbent, that target; for the unscented incumbent, u(x): the expected
    target under the input noise as the unscented transform estimates it.
    """

    trial_id: int
    parameters: Point
    unit: List[float]
    target: float
    value: float

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> "Incumbent":
        return cls(
            trial_id=int(raw["trial_id"]),
            parameters=_floats(raw["parameters"]),
            unit=[float(u) for u in raw["unit"]],
            target=float(raw["target"]),
            value=float(raw["value"]),
        )


@dataclass(frozen=True)
class Best:
    """Both incumbents: ``observed``, the best observed target (BO's answer), and
    ``unscented``, the observed point with the best u(x) (UBO's answer). Both are ``None``
    while nothing is observed."""

    strategy: str
    observations: int
    """Completed trials in the model."""
    observed: Optional[Incumbent] = None
    unscented: Optional[Incumbent] = None

    @property
    def recommended(self) -> Optional[Incumbent]:
        """The incumbent the study's strategy recommends: ``unscented`` for ``ubo``,
        ``observed`` for ``bo``."""
        return self.unscented if self.strategy == "ubo" else self.observed

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> "Best":
        observed = raw.get("observed")
        unscented = raw.get("unscented")
        return cls(
            strategy=str(raw["strategy"]),
            observations=int(raw["observations"]),
            observed=None if observed is None else Incumbent.from_json(observed),
            unscented=None if unscented is None else Incumbent.from_json(unscented),
        )


@dataclass(frozen=True)
class Prediction:
    """The model at one point, on the raw target scale: the particle mixture's ``mean`` and
    ``std``, the expected improvement ``ei`` over the strategy's incumbent value and the
    unscented expected improvement ``uei``."""

    parameters: Point
    unit: List[float]
    mean: float
    std: float
    ei: float
    uei: float

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> "Prediction":
        return cls(
            parameters=_floats(raw["parameters"]),
            unit=[float(u) for u in raw["unit"]],
            mean=float(raw["mean"]),
            std=float(raw["std"]),
            ei=float(raw["ei"]),
            uei=float(raw["uei"]),
        )


@dataclass(frozen=True)
class Token:
    """An API token, without its secret."""

    id: int
    name: str
    scope: str
    created_at: Optional[datetime]
    revoked_at: Optional[datetime] = None

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> "Token":
        return cls(
            id=int(raw["id"]),
            name=str(raw["name"]),
            scope=str(raw["scope"]),
            created_at=parse_time(raw.get("created_at")),
            revoked_at=parse_time(raw.get("revoked_at")),
        )


@dataclass(frozen=True)
class CreatedToken:
    """A new token and its secret (``ubo_`` and 43 characters), shown this once: the server
    keeps only its hash."""

    token: Token
    secret: str = field(repr=False)

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> "CreatedToken":
        return cls(token=Token.from_json(raw["token"]), secret=str(raw["secret"]))
