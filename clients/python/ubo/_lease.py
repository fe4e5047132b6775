"""Keeping a trial leased while it is evaluated: the context manager of :meth:`ubo.Trial.leased`.

The rule:

- while the body runs, a daemon thread heartbeats the trial every third of the study's
  ``lease_seconds`` (so two heartbeats may be lost before the lease runs out); the first one
  comes sooner when the trial's lease is already partly used (a resumed trial);
- a heartbeat that fails for lack of an answer or a server error is tried again at the next
  tick; one answered 409 (the lease ran out, or the trial was told meanwhile) stops them, and
  :attr:`Lease.expired` says whether the lease had run out (a late tell is still accepted);
- when the body raises :class:`ubo.Collision`, the collision is told and the exception is
  swallowed: it is the body's way of reporting an outcome;
- when the body raises anything else (``KeyboardInterrupt`` included) while the trial is still
  untold, the trial is abandoned and the exception propagates, unless a tell was tried and
  failed (the trial's ``unsent_outcome``): then the trial is left pending, so that the outcome
  can still be told (or the lease runs out), and the tell's error propagates;
- when the body ends without telling the trial, the trial is abandoned too (a warning is
  logged): a trial the client gave up on should go back to the study at once rather than hold
  its point until the lease runs out.
"""

from __future__ import annotations

import logging
import threading
from datetime import datetime, timezone
from types import TracebackType
from typing import TYPE_CHECKING, Optional, Type

from .errors import Collision, ConflictError, NotFoundError, UboError

if TYPE_CHECKING:
    from .study import Trial

log = logging.getLogger("ubo")

MIN_INTERVAL = 0.05
"""The shortest time between two heartbeats, in seconds."""

JOIN_TIMEOUT = 5.0
"""Seconds the end of a leased block waits for a heartbeat under way."""


def heartbeat_interval(lease_seconds: float) -> float:
    """How often a leased trial is heartbeaten: a third of the lease (as the Rust clients do)."""
    return max(MIN_INTERVAL, max(lease_seconds, 1.0) / 3.0)


class Lease:
    """Heartbeats a trial in a background thread while the ``with`` body runs; see the module
    for what happens when the body raises or ends without a tell. ``with trial.leased() as t``
    gives the trial itself."""

    def __init__(self, trial: "Trial", interval: Optional[float] = None) -> None:
        self.trial = trial
        self.interval = interval if interval is not None else heartbeat_interval(trial.lease_seconds)
        self.heartbeats = 0
        """Heartbeats the server accepted."""
        self.expired = False
        """True when a heartbeat found the lease had run out."""
        self.last_error: Optional[BaseException] = None
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None

    def __enter__(self) -> "Trial":
        if self._thread is not None:
            raise RuntimeError("a Lease is entered once")
        self._thread = threading.Thread(
            target=self._run, name=f"ubo-heartbeat-{self.trial.id}", daemon=True
        )
        self._thread.start()
        return self.trial

    def _first_wait(self) -> float:
        expires = self.trial.lease_expires_at
        if expires is None:
            return self.interval
        left = (expires - datetime.now(timezone.utc)).total_seconds()
        return max(MIN_INTERVAL, min(self.interval, left / 2.0))

    def _run(self) -> None:
        wait = self._first_wait()
        while not self._stop.wait(wait):
            wait = self.interval
            if self.trial.state != "pending":
                return  # told in the body: nothing to hold any more
            try:
                self.trial._extend_lease()
                self.heartbeats += 1
            except (ConflictError, NotFoundError) as e:
                # 409: expired, or told by someone else (`trial-finished`); 404: the trial or
                # its study is gone. Either way there is no lease left to extend.
                if self.trial.state != "pending":
                    return  # told while the heartbeat was under way
                self.last_error = e
                self.expired = e.kind == "lease-expired"
                log.warning("trial %s: heartbeats stopped: %s", self.trial.id, e)
                return
            except UboError as e:
                self.last_error = e
                log.warning("trial %s: heartbeat failed, trying again in %.1f s: %s", self.trial.id, wait, e)

    def stop(self) -> None:
        """Stops the heartbeats (idempotent); waits up to :data:`JOIN_TIMEOUT` seconds for a
        heartbeat under way (one that is still retrying is left to finish on its own: it can
        no longer change the trial once it is told)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(JOIN_TIMEOUT)

    def __exit__(
        self,
        exc_type: Optional[Type[BaseException]],
        exc: Optional[BaseException],
        tb: Optional[TracebackType],
    ) -> bool:
        self.stop()
        if isinstance(exc, Collision) and self.trial.state == "pending":
            self.trial.tell(collision=exc.contacts)
            return True
        if self.trial.state != "pending":
            return False
        if self.trial.unsent_outcome is not None:
            log.error(
                "trial %s: its outcome %s was not delivered; the trial is left pending (not abandoned): "
                "send it again with trial.tell_outcome(trial.unsent_outcome)",
                self.trial.id,
                self.trial.unsent_outcome.to_json(),
            )
            return False
        if exc is None:
            log.warning("trial %s: the leased block ended without a tell; abandoning it", self.trial.id)
            self.trial.abandon()
            return False
        try:
            self.trial.abandon()
        except UboError as e:
            log.warning("trial %s: could not abandon it after %r: %s", self.trial.id, exc, e)
        return False
