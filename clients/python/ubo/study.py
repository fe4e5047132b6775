"""A study and its trials, bound to the client that read them.

Which calls are retried (see :mod:`ubo._http` for the rule): every read (study, progress,
trials, best), :meth:`Study.predict`, :meth:`Trial.heartbeat`, every tell
(:meth:`Trial.tell`, :meth:`Trial.fail`, :meth:`Trial.abandon`: the server answers a repeated
identical tell with the trial unchanged), and :meth:`Study.ask` when it has a ``client_id`` (the
server then gives back the client's unfinished trials). Not retried: ask without a
``client_id``, :meth:`Study.import_trial` and :meth:`Study.delete`.
"""

from __future__ import annotations

import math
import threading
from datetime import datetime
from types import TracebackType
from typing import (
    TYPE_CHECKING,
    Any,
    Callable,
    Dict,
    Iterator,
    List,
    Mapping,
    Optional,
    Sequence,
    Tuple,
    Type,
    Union,
)

from ._http import Http, query, refused
from ._lease import Lease
from .errors import Collision, ConflictError, UboError, UnexpectedResponse
from .types import TRIAL_STATES, Best, Outcome, Parameter, Point, Prediction, Progress, parse_time

if TYPE_CHECKING:
    import pandas

PAGE_LIMIT = 1000
"""Items per page when a list is read whole (the server's largest page)."""

MAX_PREDICT_POINTS = 1000
"""Points per predict request (the server's limit); :meth:`Study.predict` splits longer lists."""

MAX_ASK = 64
"""Trials one ask may hand out."""

Objective = Callable[[Point], float]
"""What :meth:`Study.optimize` evaluates: parameters by name in the user's units -> a quality
(maximised), or raise :class:`ubo.Collision`."""


def _pages(http: Http, path: str, **filters: Any) -> Iterator[Dict[str, Any]]:
    """Every item of a paged list, page after page of the largest size."""
    offset = 0
    while True:
        page = http.json("GET", path, params=query(limit=PAGE_LIMIT, offset=offset, **filters), retry_safe=True)
        items = page["items"]
        yield from items
        offset += len(items)
        if not items or offset >= int(page["total"]):
            return


class Trial:
    """One evaluation of the objective: a point to try (:attr:`params`, in the user's units) and,
    once told, its outcome.

    A trial is also a context manager that keeps it leased while the body runs
    (``with study.ask_one() as trial:``); see :meth:`leased` for the rule.
    """

    id: int
    study_id: int
    state: str
    """``pending``, ``completed``, ``failed``, ``abandoned`` or ``expired``."""
    origin: str
    """``initial_design``, ``acquisition``, ``random`` or ``imported``."""
    parameters: Point
    unit: List[float]
    design_index: Optional[int]
    client_id: Optional[str]
    outcome: Optional[Outcome]
    target: Optional[float]
    """What the trial contributes to the model: its quality or penalised collision; ``None``
    when it is pending, failed or abandoned."""
    created_at: Optional[datetime]
    finished_at: Optional[datetime]
    lease_expires_at: Optional[datetime]
    """Until when the trial is held: for a pending trial, when its lease runs out (a heartbeat
    extends it); for an expired one, when it ran out; ``None`` once told."""
    resumed: bool
    """True when ask gave this trial back because its ``client_id`` still held it."""
    unsent_outcome: Optional[Outcome]
    """An outcome a tell could not deliver (see :meth:`tell_outcome`), ``None`` otherwise."""

    def __init__(self, study: "Study", raw: Mapping[str, Any], *, resumed: bool = False) -> None:
        self.study = study
        self.resumed = resumed
        self.unsent_outcome = None
        self._lease: Optional[Lease] = None
        self._lock = threading.Lock()
        self._update(raw)

    def _update(self, raw: Mapping[str, Any]) -> "Trial":
        with self._lock:
            return self._set(raw)

    def _set(self, raw: Mapping[str, Any]) -> "Trial":
        try:
            self.id = int(raw["id"])
            self.study_id = int(raw["study_id"])
            self.state = str(raw["state"])
            self.origin = str(raw["origin"])
            self.parameters = {str(k): float(v) for k, v in raw["parameters"].items()}
            self.unit = [float(u) for u in raw["unit"]]
            design_index = raw.get("design_index")
            self.design_index = None if design_index is None else int(design_index)
            self.client_id = raw.get("client_id")
            outcome = raw.get("outcome")
            self.outcome = None if outcome is None else Outcome.from_json(outcome)
            target = raw.get("target")
            self.target = None if target is None else float(target)
            self.created_at = parse_time(raw.get("created_at"))
            self.finished_at = parse_time(raw.get("finished_at"))
            self.lease_expires_at = parse_time(raw.get("lease_expires_at"))
        except (KeyError, TypeError, ValueError) as e:
            raise UnexpectedResponse(f"not a trial ({e!r}): {raw!r}", status=200, body=repr(raw)) from e
        return self

    @property
    def params(self) -> Point:
        """The point, by parameter name, in the user's units (the same dict as :attr:`parameters`)."""
        return self.parameters

    @property
    def quality(self) -> Optional[float]:
        """The quality told, if the outcome is a quality."""
        return self.outcome.value if self.outcome is not None and self.outcome.kind == "quality" else None

    @property
    def lease_seconds(self) -> int:
        """The study's lease length: how long a heartbeat holds the trial."""
        return self.study.lease_seconds

    @property
    def _path(self) -> str:
        return f"/v1/studies/{self.study_id}/trials/{self.id}"

    def __repr__(self) -> str:
        outcome = "" if self.outcome is None else f", outcome={self.outcome.to_json()}"
        return f"Trial(id={self.id}, study_id={self.study_id}, state={self.state!r}, params={self.parameters}{outcome})"

    def refresh(self) -> "Trial":
        """Reads the trial again (retried)."""
        return self._update(self.study._http.json("GET", self._path, retry_safe=True))

    def tell_outcome(self, outcome: Outcome) -> "Trial":
        """Tells an :class:`Outcome` (retried patiently, see :mod:`ubo._http`: telling the
        outcome a trial already has answers with the trial unchanged; a different one raises
        :class:`ubo.ConflictError`, ``outcome-conflict``). A trial whose lease ran out may still
        be told. When the tell fails all the same, and not because the API refused it (a 400,
        404, 409, 413, 415 or 422), or is interrupted, the outcome stays in
        :attr:`unsent_outcome` (cleared by a tell that arrives) and a leased block does not
        abandon the trial, so the evaluation is not lost:
        ``trial.tell_outcome(trial.unsent_outcome)`` sends it again. An abandon is retried as
        other calls are, and never kept."""
        # An abandon gives the trial up: retried as other calls are, not patiently, and never
        # kept to send again. An outcome is kept from before it is sent, so that an interrupt
        # during its retries loses nothing.
        keep = outcome.kind != "abandoned"
        if keep:
            self.unsent_outcome = outcome
        try:
            raw = self.study._http.json(
                "POST", f"{self._path}/tell", json_body={"outcome": outcome.to_json()}, retry_safe=True, patient=keep
            )
        except UboError as e:
            if keep and refused(e):
                self.unsent_outcome = None  # refused (a conflict, a bad value): resending cannot help
            elif keep and hasattr(e, "add_note"):  # Python 3.11+: the outcome shows in the traceback
                e.add_note(f"trial {self.id}: outcome {outcome.to_json()} not delivered; the trial is left pending")
            raise
        self.unsent_outcome = None
        return self._update(raw)

    def tell(self, quality: Optional[float] = None, *, collision: Optional[int] = None) -> "Trial":
        """Tells a measured quality (maximised), or with ``collision=n`` a collision with ``n``
        contacts; exactly one of the two. Returns the trial, now completed."""
        if (quality is None) == (collision is None):
            raise TypeError("tell takes a quality or collision=<contacts>, exactly one")
        if collision is not None:
            return self.tell_outcome(Outcome.collision(collision))
        assert quality is not None
        return self.tell_outcome(Outcome.quality(quality))

    def fail(self, reason: str) -> "Trial":
        """Tells that the parameters made the trial impossible to evaluate: it is left out of the
        model (and counts against the budget)."""
        return self.tell_outcome(Outcome.failed(reason))

    def abandon(self) -> "Trial":
        """Gives the trial up for reasons unrelated to its parameters: never modelled, and it
        does not count against the budget."""
        return self.tell_outcome(Outcome.abandoned())

    def heartbeat(self) -> "Trial":
        """Extends the lease by the study's ``lease_seconds`` from now (retried). A trial whose
        lease already ran out, or that was told, raises :class:`ubo.ConflictError`."""
        return self._update(self.study._http.json("POST", f"{self._path}/heartbeat", json_body={}, retry_safe=True))

    def _extend_lease(self) -> None:
        """A heartbeat that updates only the lease, and only while the trial is untold here: a
        heartbeat answered after a tell must not make the trial look pending again."""
        raw = self.study._http.json("POST", f"{self._path}/heartbeat", json_body={}, retry_safe=True)
        with self._lock:
            if self.state == "pending":
                self.lease_expires_at = parse_time(raw.get("lease_expires_at"))

    def leased(self, interval: Optional[float] = None) -> Lease:
        """A context manager that heartbeats the trial in a background thread while its body runs
        (every ``interval`` seconds, by default a third of the study's ``lease_seconds``).

        If the body raises :class:`ubo.Collision`, the collision is told and the exception
        swallowed. If it raises anything else while the trial is untold, the trial is abandoned
        and the exception propagates. If it ends without telling, the trial is abandoned. See
        :mod:`ubo._lease`.
        """
        return Lease(self, interval)

    def __enter__(self) -> "Trial":
        if self._lease is not None:
            raise RuntimeError(f"trial {self.id} is already leased by a with block")
        self._lease = self.leased()
        return self._lease.__enter__()

    def __exit__(
        self,
        exc_type: Optional[Type[BaseException]],
        exc: Optional[BaseException],
        tb: Optional[TracebackType],
    ) -> bool:
        lease, self._lease = self._lease, None
        assert lease is not None
        return lease.__exit__(exc_type, exc, tb)

    def as_record(self, parameter_names: Sequence[str]) -> Dict[str, Any]:
        """The trial as one flat dict: id, state, origin, ``params_<name>`` per parameter, the
        outcome's kind, quality, contacts and reason, the model target, and the times."""
        outcome = self.outcome
        record: Dict[str, Any] = {
            "id": self.id,
            "study_id": self.study_id,
            "state": self.state,
            "origin": self.origin,
            "design_index": self.design_index,
            "client_id": self.client_id,
        }
        for name in parameter_names:
            record[f"params_{name}"] = self.parameters.get(name, math.nan)
        record.update(
            outcome=None if outcome is None else outcome.kind,
            quality=None if outcome is None else outcome.value,
            contacts=None if outcome is None else outcome.contacts,
            reason=None if outcome is None else outcome.reason,
            target=self.target,
            created_at=self.created_at,
            finished_at=self.finished_at,
        )
        return record


class Study:
    """A study on the server: its parameters, resolved settings and progress as last read, and
    the calls that run it."""

    id: int
    name: str
    parameters: List[Parameter]
    settings: Dict[str, Any]
    """The resolved settings (strategy, input_noise, initial_design, lease_seconds,
    hyperparameters, collision_penalty, seed, ...), as the server shows them."""
    metadata: Dict[str, Any]
    created_at: Optional[datetime]
    progress: Progress
    """The progress when the study was last read; :meth:`get_progress` reads it anew."""

    def __init__(self, http: Http, raw: Mapping[str, Any]) -> None:
        self._http = http
        self._update(raw)

    def _update(self, raw: Mapping[str, Any]) -> "Study":
        try:
            self.id = int(raw["id"])
            self.name = str(raw["name"])
            self.parameters = [Parameter.from_json(p) for p in raw["parameters"]]
            self.settings = dict(raw["settings"])
            self.metadata = dict(raw.get("metadata") or {})
            self.created_at = parse_time(raw.get("created_at"))
            self.progress = Progress.from_json(raw["progress"])
        except (KeyError, TypeError, ValueError) as e:
            raise UnexpectedResponse(f"not a study ({e!r}): {raw!r}", status=200, body=repr(raw)) from e
        return self

    def __repr__(self) -> str:
        names = ", ".join(p.name for p in self.parameters)
        return f"Study(id={self.id}, name={self.name!r}, parameters=[{names}], strategy={self.strategy!r})"

    @property
    def _path(self) -> str:
        return f"/v1/studies/{self.id}"

    @property
    def parameter_names(self) -> List[str]:
        """The parameters' names, in the study's order."""
        return [p.name for p in self.parameters]

    @property
    def strategy(self) -> str:
        """``ubo`` or ``bo``."""
        return str(self.settings.get("strategy", ""))

    @property
    def lease_seconds(self) -> int:
        """Seconds an asked trial is held without a heartbeat."""
        return int(self.settings.get("lease_seconds", 600))

    def refresh(self) -> "Study":
        """Reads the study again: settings, metadata and progress (retried)."""
        return self._update(self._http.json("GET", self._path, retry_safe=True))

    def get_progress(self) -> Progress:
        """Reads the progress (trials by state, budget left) and keeps it in :attr:`progress`."""
        self.progress = Progress.from_json(self._http.json("GET", f"{self._path}/progress", retry_safe=True))
        return self.progress

    def delete(self) -> None:
        """Deletes the study and all its trials (not retried)."""
        self._http.request("DELETE", self._path, retry_safe=False).close()

    def ask(self, count: int = 1, client_id: Optional[str] = None) -> List[Trial]:
        """Asks for ``count`` (1 to 64) new trials, all pending and leased.

        Initial-design points come first, then maximisers of the acquisition function. With a
        ``client_id``, a client that still holds unfinished trials gets those back instead
        (:attr:`Trial.resumed`), which makes the call retry-safe: it is retried only then. A spent
        budget raises :class:`ubo.ConflictError` (``budget-exhausted``).
        """
        body: Dict[str, Any] = {"count": count}
        if client_id is not None:
            body["client_id"] = client_id
        raw = self._http.json("POST", f"{self._path}/ask", json_body=body, retry_safe=client_id is not None)
        resumed = bool(raw.get("resumed", False))
        return [Trial(self, t, resumed=resumed) for t in raw["trials"]]

    def ask_one(self, client_id: Optional[str] = None) -> Trial:
        """Asks for one trial. The trial is a context manager that keeps it leased:
        ``with study.ask_one() as trial: trial.tell(f(trial.params))``."""
        return self.ask(1, client_id=client_id)[0]

    def trial(self, trial_id: int) -> Trial:
        """One trial of the study (retried)."""
        return Trial(self, self._http.json("GET", f"{self._path}/trials/{trial_id}", retry_safe=True))

    def trials(self, state: Optional[str] = None) -> List[Trial]:
        """Every trial of the study in trial order (all pages), or only those in ``state``
        (one of :data:`ubo.types.TRIAL_STATES`). Retried."""
        if state is not None and state not in TRIAL_STATES:
            raise ValueError(f"state must be one of {', '.join(TRIAL_STATES)}, got {state!r}")
        return [Trial(self, t) for t in _pages(self._http, f"{self._path}/trials", state=state)]

    def import_trial(
        self,
        parameters: Mapping[str, float],
        quality: Optional[float] = None,
        *,
        collision: Optional[int] = None,
        outcome: Optional[Outcome] = None,
    ) -> Trial:
        """Tells without ask: adds a finished trial at ``parameters`` (every parameter, inside
        its bounds), with a quality, ``collision=n`` or any :class:`Outcome`; exactly one. It
        enters the model like any other and does not count as asked. Not retried."""
        given = [x for x in (quality, collision, outcome) if x is not None]
        if len(given) != 1:
            raise TypeError("import_trial takes a quality, collision=<contacts> or outcome=<Outcome>, exactly one")
        if outcome is None:
            outcome = Outcome.quality(quality) if quality is not None else Outcome.collision(collision or 0)
        body = {"parameters": {k: float(v) for k, v in parameters.items()}, "outcome": outcome.to_json()}
        return Trial(self, self._http.json("POST", f"{self._path}/trials", json_body=body, retry_safe=False))

    def best(self) -> Best:
        """Both incumbents: the best observed target and the unscented best with its u(x)
        (:attr:`Best.recommended` is the strategy's answer). Retried."""
        return Best.from_json(self._http.json("GET", f"{self._path}/best", retry_safe=True))

    def predict(self, points: Sequence[Mapping[str, float]]) -> List[Prediction]:
        """The model's mean, std, EI and UEI at each point (a dict with every parameter), in
        order; more than 1000 points go in several requests. Before any completed trial it
        raises :class:`ubo.ConflictError` (``no-observations``). Retried."""
        out: List[Prediction] = []
        points = list(points)
        if not points:
            return out
        for start in range(0, len(points), MAX_PREDICT_POINTS):
            chunk = [{k: float(v) for k, v in p.items()} for p in points[start : start + MAX_PREDICT_POINTS]]
            raw = self._http.json("POST", f"{self._path}/predict", json_body={"points": chunk}, retry_safe=True)
            out.extend(Prediction.from_json(p) for p in raw["predictions"])
        return out

    def optimize(
        self,
        fn: Objective,
        n_trials: Optional[int] = None,
        *,
        client_id: Optional[str] = None,
        catch: Union[Type[Exception], Tuple[Type[Exception], ...]] = (),
        callback: Optional[Callable[[Trial], None]] = None,
    ) -> Best:
        """Runs ask -> ``fn(params)`` -> tell ``n_trials`` times, or until the budget is spent
        (``n_trials=None`` needs a budget), and returns :meth:`best`.

        Each trial is leased (heartbeats while ``fn`` runs). ``fn`` returns the quality, or raises
        :class:`ubo.Collision` for a collision. Any other exception is told as a failed trial
        (reason ``"<Type>: <message>"``) and then, as in optuna, stops the run by propagating,
        unless it is an instance of ``catch``: then the run goes on. ``KeyboardInterrupt``
        abandons the trial and propagates. ``callback(trial)`` runs after each tell. With a
        ``client_id`` the asks are retried, and a restarted run first gets the trials that
        client still holds. A tell that fails after its retries stops the run with its error,
        the trial left pending rather than abandoned (the outcome is in the error's notes and
        the log): with a ``client_id`` the next run gets that trial back.
        """
        if n_trials is not None and n_trials < 0:
            raise ValueError(f"n_trials must be >= 0, got {n_trials}")
        if n_trials is None and self.progress.budget is None and self.refresh().progress.budget is None:
            raise ValueError("optimize without n_trials runs until the budget is spent, and this study has none")
        done = 0
        while n_trials is None or done < n_trials:
            try:
                trial = self.ask_one(client_id=client_id)
            except ConflictError as e:
                if e.kind == "budget-exhausted":
                    break
                raise
            with trial:
                try:
                    value = fn(dict(trial.parameters))
                except Collision as c:
                    trial.tell(collision=c.contacts)
                except Exception as e:
                    trial.fail(f"{type(e).__name__}: {e}")
                    if not isinstance(e, catch):
                        raise
                else:
                    trial.tell(quality=value)
            done += 1
            if callback is not None:
                callback(trial)
        return self.best()

    def trials_as_records(self, state: Optional[str] = None) -> List[Dict[str, Any]]:
        """Every trial (or those in ``state``) as a flat dict, see :meth:`Trial.as_record`."""
        names = self.parameter_names
        return [t.as_record(names) for t in self.trials(state)]

    def trials_dataframe(self, state: Optional[str] = None) -> "pandas.DataFrame":
        """The trials as a pandas DataFrame, one row per trial, the columns of
        :meth:`trials_as_records`. Needs pandas (``pip install 'ubo-client[pandas]'``)."""
        try:
            import pandas
        except ImportError as e:
            raise ImportError(
                "Study.trials_dataframe needs pandas: pip install 'ubo-client[pandas]' "
                "(or use Study.trials_as_records, which needs nothing)"
            ) from e
        records = self.trials_as_records(state)
        names = self.parameter_names
        columns = (
            ["id", "study_id", "state", "origin", "design_index", "client_id"]
            + [f"params_{n}" for n in names]
            + ["outcome", "quality", "contacts", "reason", "target", "created_at", "finished_at"]
        )
        frame: pandas.DataFrame = pandas.DataFrame.from_records(records, columns=columns)
        for column in ("created_at", "finished_at"):
            frame[column] = pandas.to_datetime(frame[column], utc=True)
        return frame
