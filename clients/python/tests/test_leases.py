"""The lease context manager: heartbeats while the body runs, abandon on an exception or on no
tell, a Collision told. Studies with 1-second leases keep the waits short."""

from __future__ import annotations

import time

import pytest

import ubo
from conftest import FAST


@pytest.fixture
def short(client: ubo.Client) -> ubo.Study:
    return client.create_study("short-lease", {"x": (0.0, 1.0)}, lease_seconds=1, **dict(FAST, hyperparameters={"mode": "map"}))


def test_without_heartbeats_a_trial_expires(short: ubo.Study) -> None:
    trial = short.ask_one()
    time.sleep(1.2)
    assert trial.refresh().state == "expired"
    assert short.get_progress().expired == 1
    trial.tell(0.5)  # a late tell is accepted
    assert trial.state == "completed"


def test_heartbeats_keep_the_trial_held_while_the_body_runs(short: ubo.Study) -> None:
    trial = short.ask_one()
    first_lease = trial.lease_expires_at
    lease = trial.leased()
    assert lease.interval == pytest.approx(1 / 3)
    with lease as held:
        assert held is trial
        time.sleep(1.5)
        assert trial.lease_expires_at is not None and first_lease is not None
        assert trial.lease_expires_at > first_lease
        assert trial.refresh().state == "pending"
        trial.tell(0.7)
    assert lease.heartbeats >= 3 and not lease.expired
    assert trial.refresh().state == "completed" and trial.quality == 0.7


def test_with_ask_one_and_an_exception_abandons_and_reraises(short: ubo.Study) -> None:
    with pytest.raises(RuntimeError, match="gripper jammed"):
        with short.ask_one() as trial:
            raise RuntimeError("gripper jammed")
    assert trial.state == "abandoned"
    assert trial.refresh().state == "abandoned"


def test_keyboard_interrupt_abandons_too(short: ubo.Study) -> None:
    with pytest.raises(KeyboardInterrupt):
        with short.ask_one() as trial:
            raise KeyboardInterrupt
    assert trial.refresh().state == "abandoned"


def test_an_exception_after_the_tell_keeps_the_outcome(short: ubo.Study) -> None:
    with pytest.raises(ValueError):
        with short.ask_one() as trial:
            trial.tell(0.2)
            raise ValueError("logging failed")
    assert trial.refresh().quality == 0.2


def test_a_body_that_ends_without_a_tell_abandons_the_trial(short: ubo.Study) -> None:
    with short.ask_one() as trial:
        pass
    assert trial.refresh().state == "abandoned"


def test_collision_raised_in_the_body_is_told(short: ubo.Study) -> None:
    with short.ask_one() as trial:
        raise ubo.Collision(2)
    assert trial.refresh().outcome == ubo.Outcome.collision(2)


def test_a_trial_is_leased_by_one_block_at_a_time(short: ubo.Study) -> None:
    trial = short.ask_one()
    with trial:
        with pytest.raises(RuntimeError):
            with trial:
                pass
        trial.tell(0.1)
    lease = trial.leased()
    with lease:
        pass
    with pytest.raises(RuntimeError):
        lease.__enter__()


def test_a_lease_that_ran_out_stops_the_heartbeats_and_a_late_tell_counts(short: ubo.Study) -> None:
    trial = short.ask_one()
    time.sleep(1.1)
    lease = trial.leased(interval=0.05)
    with lease:
        time.sleep(0.3)
        assert lease.expired and lease.heartbeats == 0
        assert isinstance(lease.last_error, ubo.ConflictError)
        trial.tell(0.4)
    assert trial.refresh().state == "completed"


def test_heartbeats_stop_when_the_trial_is_gone_or_told_elsewhere(client: ubo.Client, short: ubo.Study) -> None:
    # Told by another process: 409 trial-finished, not an expiry.
    trial = short.ask_one()
    short.trial(trial.id).tell(0.3)
    lease = trial.leased(interval=0.05)
    with lease:
        time.sleep(0.3)
        assert lease.heartbeats == 0 and not lease.expired
        assert isinstance(lease.last_error, ubo.ConflictError) and lease.last_error.kind == "trial-finished"
        assert trial.refresh().state == "completed"  # so the block's end abandons nothing
    # The study deleted under it: 404, and the heartbeats stop rather than retry for ever.
    gone = client.create_study("gone", {"x": (0.0, 1.0)}, lease_seconds=1, **dict(FAST, hyperparameters={"mode": "map"}))
    trial = gone.ask_one()
    gone.delete()
    lease = trial.leased(interval=0.05)
    with pytest.raises(ubo.NotFoundError):
        with lease:
            time.sleep(0.3)
            assert lease.heartbeats == 0 and not lease.expired
            assert isinstance(lease.last_error, ubo.NotFoundError)
            assert not lease._thread.is_alive()  # type: ignore[attr-defined]
