"""Retries, Retry-After, connection failures and environment defaults, against a scripted stub
server (no ubo binary needed)."""

from __future__ import annotations

import threading
import time
from datetime import datetime, timedelta, timezone
from email.utils import format_datetime
from typing import Any, Dict, List

import pytest

import ubo
from ubo._http import Http, parse_retry_after
from stub import STUDY, TRIAL, UNAVAILABLE, Reply, Stub
from conftest import free_port

OK_STUDY: Reply = (200, {}, STUDY)


def fast_client(url: str, retries: int = 3) -> ubo.Client:
    return ubo.Client(url, timeout=5, retries=retries, backoff=0.01)


def test_get_is_retried_on_503_until_it_succeeds() -> None:
    with Stub([UNAVAILABLE, UNAVAILABLE, OK_STUDY]) as stub, fast_client(stub.url) as client:
        study = client.study(1)
    assert study.name == "stub"
    assert [r[:2] for r in stub.requests] == [("GET", "/v1/studies/1")] * 3


def test_503_after_the_last_retry_raises_the_problem() -> None:
    with Stub([UNAVAILABLE]) as stub, fast_client(stub.url, retries=2) as client:
        with pytest.raises(ubo.ServiceUnavailableError) as caught:
            client.study(1)
    assert len(stub.requests) == 3
    e = caught.value
    assert isinstance(e, ubo.ProblemError)
    assert (e.status, e.kind, e.detail, e.retry_after) == (503, "engine-timeout", "slow", 0.0)


def test_other_error_statuses_are_not_retried() -> None:
    missing = (404, {"Content-Type": "application/problem+json"}, {"type": "/problems/study-not-found", "title": "Study not found", "status": 404, "detail": "study 1 does not exist"})
    with Stub([missing, OK_STUDY]) as stub, fast_client(stub.url) as client:
        with pytest.raises(ubo.NotFoundError):
            client.study(1)
    assert len(stub.requests) == 1


def test_ask_without_client_id_is_sent_once() -> None:
    asked: Reply = (200, {}, {"trials": [TRIAL], "resumed": False})
    with Stub([OK_STUDY, UNAVAILABLE, asked]) as stub, fast_client(stub.url) as client:
        study = client.study(1)
        with pytest.raises(ubo.ServiceUnavailableError):
            study.ask()
    assert [r[:2] for r in stub.requests] == [("GET", "/v1/studies/1"), ("POST", "/v1/studies/1/ask")]


def test_ask_with_client_id_is_retried() -> None:
    asked: Reply = (200, {}, {"trials": [TRIAL], "resumed": True})
    with Stub([OK_STUDY, UNAVAILABLE, asked]) as stub, fast_client(stub.url) as client:
        trials = client.study(1).ask(client_id="arm-1")
    assert [t.id for t in trials] == [1] and trials[0].resumed
    assert stub.requests[1:] == [("POST", "/v1/studies/1/ask", {"count": 1, "client_id": "arm-1"})] * 2


def test_tell_and_heartbeat_are_retried() -> None:
    told = dict(TRIAL, state="completed", outcome={"kind": "quality", "value": 0.5}, target=0.5, lease_expires_at=None)
    with Stub([OK_STUDY, UNAVAILABLE, (200, {}, TRIAL), UNAVAILABLE, (200, {}, told)]) as stub, fast_client(stub.url) as client:
        trial = ubo.Trial(client.study(1), TRIAL)
        trial.heartbeat()
        trial.tell(0.5)
    assert trial.state == "completed" and trial.quality == 0.5 and trial.lease_expires_at is None
    paths = [r[1] for r in stub.requests[1:]]
    assert paths == ["/v1/studies/1/trials/1/heartbeat"] * 2 + ["/v1/studies/1/trials/1/tell"] * 2
    assert stub.requests[-1][2] == {"outcome": {"kind": "quality", "value": 0.5}}


def test_create_study_and_import_are_sent_once() -> None:
    with Stub([UNAVAILABLE, OK_STUDY]) as stub, fast_client(stub.url) as client:
        with pytest.raises(ubo.ServiceUnavailableError):
            client.create_study("s", {"x": (0, 1)})
        assert len(stub.requests) == 1
        study = client.study(1)
        stub.replies = [UNAVAILABLE, (201, {}, TRIAL)]
        with pytest.raises(ubo.ServiceUnavailableError):
            study.import_trial({"x": 0.5}, 0.1)
    assert [r[1] for r in stub.requests] == ["/v1/studies", "/v1/studies/1", "/v1/studies/1/trials"]


def test_retry_after_is_honoured() -> None:
    later = (503, {"Retry-After": "1"}, "busy")
    with Stub([later, OK_STUDY]) as stub, fast_client(stub.url) as client:
        start = time.monotonic()
        client.study(1)
        elapsed = time.monotonic() - start
    assert len(stub.requests) == 2
    assert 0.95 <= elapsed < 3.0, elapsed


def test_parse_retry_after() -> None:
    now = datetime(2026, 1, 1, tzinfo=timezone.utc)
    assert parse_retry_after("3", now) == 3.0
    assert parse_retry_after(" 0 ", now) == 0.0
    assert parse_retry_after(format_datetime(now + timedelta(seconds=7), usegmt=True), now) == 7.0
    assert parse_retry_after(format_datetime(now - timedelta(seconds=7), usegmt=True), now) == 0.0
    assert parse_retry_after("soon", now) is None
    assert parse_retry_after(None, now) is None


def test_backoff_grows_exponentially_with_jitter() -> None:
    http = Http("http://127.0.0.1:1", token=None, timeout=1, retries=3, backoff=0.1, max_backoff=1.0)
    for attempt, cap in [(0, 0.1), (1, 0.2), (2, 0.4), (3, 0.8), (4, 1.0), (9, 1.0)]:
        delays = {http.delay(attempt) for _ in range(50)}
        assert all(cap / 2 <= d < cap for d in delays), (attempt, delays)
        assert len(delays) > 1
    http.close()


def test_connection_refused_is_retried_then_raised() -> None:
    url = f"http://127.0.0.1:{free_port()}"
    with fast_client(url, retries=2) as client:
        with pytest.raises(ubo.ConnectionFailed) as caught:
            client.study(1)
        assert caught.value.attempts == 3
        assert isinstance(caught.value, ConnectionError) and isinstance(caught.value, ubo.UboError)
        assert "after 3 attempts" in str(caught.value)
        with pytest.raises(ubo.ConnectionFailed) as caught:
            client.create_study("s", {"x": (0, 1)})
        assert caught.value.attempts == 1


def test_a_server_that_starts_late_is_waited_for() -> None:
    port = free_port()
    stubs = []

    def start_later() -> None:
        time.sleep(0.4)
        stubs.append(Stub([(200, {}, {"status": "ok"})], port=port).__enter__())

    thread = threading.Thread(target=start_later)
    thread.start()
    try:
        with ubo.Client(f"http://127.0.0.1:{port}", retries=8, backoff=0.1, max_backoff=0.4) as client:
            start = time.monotonic()
            assert client.health() == {"status": "ok"}
            assert time.monotonic() - start >= 0.35
    finally:
        thread.join()
        for s in stubs:
            s.__exit__()
    assert len(stubs[0].requests) == 1


def test_wait_healthy_waits_for_a_late_server_and_gives_up_at_its_timeout() -> None:
    port = free_port()
    with ubo.Client(f"http://127.0.0.1:{port}", retries=0) as client:
        start = time.monotonic()
        with pytest.raises(ubo.ConnectionFailed):
            client.wait_healthy(timeout=0.2)
        assert 0.2 <= time.monotonic() - start < 2
        stubs: List[Stub] = []
        timer = threading.Timer(0.3, lambda: stubs.append(Stub([(200, {}, {"status": "ok"})], port=port).__enter__()))
        timer.start()
        try:
            client.wait_healthy(timeout=5)
        finally:
            timer.join()
            for s in stubs:
                s.__exit__()
    assert stubs and len(stubs[0].requests) == 1


def test_a_read_timeout_is_not_retried() -> None:
    with Stub([OK_STUDY]) as stub, ubo.Client(stub.url, timeout=0.2, retries=3, backoff=0.01) as client:
        stub.delay = 0.5
        with pytest.raises(ubo.ConnectionFailed) as caught:
            client.study(1)
        assert caught.value.attempts == 1 and "ReadTimeout" in str(caught.value)
        stub.delay = 0.0
        assert client.study(1).id == 1
    assert len(stub.requests) == 2


def test_an_error_body_that_is_not_a_problem_still_raises_problem_error() -> None:
    with Stub([(502, {}, "bad gateway")]) as stub, fast_client(stub.url) as client:
        with pytest.raises(ubo.ProblemError) as caught:
            client.study(1)
    e = caught.value
    assert (e.type, e.status, e.title, e.detail, e.body, e.errors) == ("about:blank", 502, "Bad Gateway", "bad gateway", "bad gateway", [])


def test_a_success_body_that_is_not_json_raises_unexpected_response() -> None:
    with Stub([(200, {}, "<html>")]) as stub, fast_client(stub.url) as client:
        with pytest.raises(ubo.UnexpectedResponse) as caught:
            client.study(1)
    assert caught.value.body == "<html>"


def test_url_and_token_come_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    with Stub([(200, {}, {"status": "ok"})]) as stub:
        monkeypatch.setenv("UBO_URL", stub.url)
        monkeypatch.setenv("UBO_TOKEN", "ubo_secret")
        with ubo.Client() as client:
            client.health()
            assert client.url == stub.url and client.has_token
        with ubo.Client(token="") as client:
            client.health()
            assert not client.has_token
    assert stub.headers[0]["authorization"] == "Bearer ubo_secret"
    assert "authorization" not in stub.headers[1]


def test_default_url(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("UBO_URL", raising=False)
    with ubo.Client() as client:
        assert client.url == ubo.DEFAULT_URL == "http://127.0.0.1:8080"


def test_a_url_without_its_scheme_is_refused_at_once() -> None:
    with pytest.raises(ValueError, match="http://"):
        ubo.Client("127.0.0.1:8080")


def test_problem_errors_pickle_and_print() -> None:
    import pickle

    e = ubo.InvalidRequestError(
        type="/problems/invalid-request", title="Invalid request", status=422, detail="bad",
        errors=[ubo.FieldError("/count", "count must be between 1 and 64, got 0")], method="POST", url="u",
    )
    again: Any = pickle.loads(pickle.dumps(e))
    assert type(again) is ubo.InvalidRequestError and again.errors == e.errors
    assert str(e) == "POST u: 422 invalid-request: bad; /count: count must be between 1 and 64, got 0"


def test_outcome_checks_values_before_sending() -> None:
    with pytest.raises(ValueError):
        ubo.Outcome.quality(float("nan"))
    with pytest.raises(TypeError):
        ubo.Outcome.quality("0.5")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        ubo.Collision(-1)
    assert ubo.Outcome.failed("é" * 1000).reason == "é" * 1000  # characters, not bytes
    assert len(ubo.Outcome.failed("é" * 1001).reason or "") == 1000
    body: Dict[str, Any] = ubo.Outcome.collision(0).to_json()
    assert body == {"kind": "collision", "contacts": 0}


def test_a_failed_heartbeat_is_tried_again_at_the_next_tick(caplog: pytest.LogCaptureFixture) -> None:
    broken: Reply = (500, {"Content-Type": "application/problem+json"}, {"type": "/problems/storage-error", "title": "Storage error", "status": 500, "detail": "disk"})
    with Stub([OK_STUDY, broken, (200, {}, TRIAL)]) as stub, fast_client(stub.url, retries=0) as client:
        trial = ubo.Trial(client.study(1), TRIAL)
        lease = trial.leased(interval=0.05)
        with lease:
            deadline = time.monotonic() + 5
            while lease.heartbeats < 2 and time.monotonic() < deadline:
                time.sleep(0.02)
            stub.replies = [(200, {}, dict(TRIAL, state="completed", outcome={"kind": "quality", "value": 0.1}, target=0.1))]
            trial.tell(0.1)
    assert lease.heartbeats >= 2 and not lease.expired
    assert isinstance(lease.last_error, ubo.ProblemError) and lease.last_error.status == 500
    assert "heartbeat failed" in caplog.text
    assert [r[1] for r in stub.requests[1:4]] == ["/v1/studies/1/trials/1/heartbeat"] * 3


STORAGE_ERROR: Reply = (500, {"Content-Type": "application/problem+json"}, {"type": "/problems/storage-error", "title": "Storage error", "status": 500, "detail": "pool timed out"})
TOLD: Dict[str, Any] = dict(TRIAL, state="completed", outcome={"kind": "quality", "value": 0.42}, target=0.42, lease_expires_at=None)


@pytest.mark.parametrize("status", [408, 500, 502, 504])
def test_server_failures_are_retried_for_retry_safe_calls(status: int) -> None:
    failed: Reply = (status, {}, "failed")
    with Stub([failed, OK_STUDY]) as stub, fast_client(stub.url) as client:
        assert client.study(1).id == 1
    assert len(stub.requests) == 2


def test_a_tell_is_retried_past_the_clients_retries_and_after_a_read_timeout() -> None:
    with Stub([OK_STUDY] + [STORAGE_ERROR] * 5 + [(200, {}, TOLD)]) as stub, ubo.Client(stub.url, timeout=0.2, retries=1, backoff=0.01) as client:
        trial = ubo.Trial(client.study(1), TRIAL)
        trial.tell(0.42)
        assert trial.state == "completed" and trial.unsent_outcome is None
        assert len(stub.requests) == 1 + 6
        # A read timeout: the answer may still come, and telling again is harmless.
        stub.replies = [(200, {}, TOLD)]
        stub.delay = 0.5
        threading.Timer(0.3, lambda: setattr(stub, "delay", 0.0)).start()
        trial.tell(0.42)
    assert trial.state == "completed"


def test_a_tell_that_fails_leaves_the_trial_pending_with_its_outcome(caplog: pytest.LogCaptureFixture) -> None:
    with Stub([OK_STUDY, STORAGE_ERROR]) as stub, fast_client(stub.url) as client:
        trial = ubo.Trial(client.study(1), TRIAL)
        with pytest.raises(ubo.ProblemError) as caught:
            with trial:
                trial.tell(0.42)
        tells = [r[2] for r in stub.requests if r[1].endswith("/tell")]
        assert tells == [{"outcome": {"kind": "quality", "value": 0.42}}] * 9, "retried 8 times, never abandoned"
        assert trial.state == "pending" and trial.unsent_outcome == ubo.Outcome.quality(0.42)
        assert "not delivered" in caplog.text
        if hasattr(caught.value, "__notes__"):
            assert "0.42" in caught.value.__notes__[0]
        # Sent again once the server is back: delivered, and the outcome is no longer unsent.
        stub.replies = [(200, {}, TOLD)]
        trial.tell_outcome(trial.unsent_outcome)
    assert trial.state == "completed" and trial.unsent_outcome is None


def test_a_refused_tell_keeps_no_outcome_to_resend() -> None:
    invalid: Reply = (422, {"Content-Type": "application/problem+json"}, {"type": "/problems/invalid-request", "title": "Invalid request", "status": 422, "detail": "reason has a NUL"})
    with Stub([OK_STUDY, invalid]) as stub, fast_client(stub.url) as client:
        trial = ubo.Trial(client.study(1), TRIAL)
        with pytest.raises(ubo.InvalidRequestError):
            trial.fail("bad\x00reason")
        assert trial.unsent_outcome is None, "resending a refused outcome cannot help"
        assert len(stub.requests) == 2, "a refusal is not retried"


def test_an_abandon_is_not_retried_patiently() -> None:
    with Stub([OK_STUDY, STORAGE_ERROR]) as stub, fast_client(stub.url) as client:
        trial = ubo.Trial(client.study(1), TRIAL)
        with pytest.raises(ubo.ProblemError):
            trial.abandon()
        assert trial.unsent_outcome is None
        assert len(stub.requests) == 1 + 4, "the client's 3 retries, not the patient 8"


@pytest.mark.parametrize("status", [401, 403, 507, 520])
def test_a_tell_failing_otherwise_than_by_a_refusal_keeps_its_outcome(status: int) -> None:
    failed: Reply = (status, {}, "failed")
    with Stub([OK_STUDY, failed]) as stub, fast_client(stub.url) as client:
        trial = ubo.Trial(client.study(1), TRIAL)
        with pytest.raises(ubo.ProblemError):
            with trial:
                trial.tell(0.42)
        assert trial.unsent_outcome == ubo.Outcome.quality(0.42)
        assert all(r[2] != {"outcome": {"kind": "abandoned"}} for r in stub.requests), "not abandoned"
