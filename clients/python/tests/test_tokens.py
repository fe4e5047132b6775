"""Tokens (401, 403, scopes, revocation, UBO_TOKEN) against a server started with a bootstrap
token, and real 503s from a server whose engine timeout no engine call can meet."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import pytest

import ubo
from conftest import BOOTSTRAP_TOKEN, FAST, Server, start_server, stop_server


@pytest.fixture
def admin(tokened_server: Server, monkeypatch: pytest.MonkeyPatch) -> Iterator[ubo.Client]:
    monkeypatch.delenv("UBO_TOKEN", raising=False)
    with ubo.Client(tokened_server.url, BOOTSTRAP_TOKEN, retries=0) as c:
        yield c


def test_no_token_is_401(tokened_server: Server, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("UBO_TOKEN", raising=False)
    with ubo.Client(tokened_server.url) as anonymous:
        assert anonymous.health() == {"status": "ok"}  # operations stay open
        with pytest.raises(ubo.AuthenticationError) as caught:
            anonymous.studies()
    e = caught.value
    assert (e.status, e.kind, e.title) == (401, "unauthorized", "API token needed")
    with ubo.Client(tokened_server.url, "ubo_" + "B" * 43) as stranger:
        with pytest.raises(ubo.AuthenticationError, match="not one of this server's"):
            stranger.studies()


def test_scopes_and_revocation(admin: ubo.Client, tokened_server: Server) -> None:
    study = admin.create_study("tokened", {"x": (0, 1), "y": (-2, 2)}, **FAST)
    read = admin.create_token("dashboard", "read")
    write = admin.create_token("robot", "write")
    assert read.secret.startswith("ubo_") and len(read.secret) == 47
    assert read.secret not in repr(read)
    assert (read.token.name, read.token.scope, read.token.revoked_at) == ("dashboard", "read", None)
    with ubo.Client(tokened_server.url, write.secret) as robot:
        trial = robot.study(study.id).ask_one()
        trial.tell(0.3)
        with pytest.raises(ubo.PermissionDeniedError) as caught:
            robot.create_study("nope", {"x": (0, 1)})
        assert (caught.value.status, caught.value.kind) == (403, "insufficient-scope")
        assert "admin" in caught.value.detail
    with ubo.Client(tokened_server.url, read.secret) as dashboard:
        seen = dashboard.study(study.id)
        assert seen.trial(trial.id).quality == 0.3
        assert dashboard.study(study.id).best().observations == 1
        with pytest.raises(ubo.PermissionDeniedError):
            seen.ask()
        with pytest.raises(ubo.PermissionDeniedError):
            dashboard.tokens()
        names = {t.name: t for t in admin.tokens()}
        assert {"bootstrap", "dashboard", "robot"} <= set(names) and names["bootstrap"].scope == "admin"
        revoked = admin.revoke_token(read.token.id)
        assert revoked.id == read.token.id and revoked.revoked_at is not None
        assert admin.revoke_token(read.token.id) == revoked  # idempotent
        with pytest.raises(ubo.AuthenticationError, match="revoked"):
            dashboard.studies()
    with pytest.raises(ubo.NotFoundError) as caught2:
        admin.revoke_token(10**9)
    assert caught2.value.kind == "token-not-found"
    with pytest.raises(ValueError):
        admin.create_token("x", "root")


def test_token_from_the_environment(tokened_server: Server, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UBO_TOKEN", BOOTSTRAP_TOKEN)
    monkeypatch.setenv("UBO_URL", tokened_server.url)
    with ubo.Client() as client:
        assert client.has_token
        assert client.create_study("env", {"x": (0, 1)}).name == "env"


@pytest.fixture(scope="module")
def slow_engine(ubo_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A server whose engine timeout (1 ms) every model-based ask exceeds: it answers 503."""
    workdir = tmp_path_factory.mktemp("slow")
    s = start_server(ubo_bin, workdir, env={"UBO_ENGINE_TIMEOUT": "0.001"})
    yield s
    stop_server(s)


def asks_answered_503(client: ubo.Client) -> int:
    """The server's count of asks it answered 503, from /metrics."""
    labels = ('route="/v1/studies/{study_id}/ask"', 'method="POST"', 'status="503"')
    return sum(
        int(line.rsplit(" ", 1)[1])
        for line in client.metrics().splitlines()
        if line.startswith("ubo_http_requests_total{") and all(label in line for label in labels)
    )


def test_real_503s_are_retried_for_ask_with_client_id_only(slow_engine: Server) -> None:
    with ubo.Client(slow_engine.url, retries=2, backoff=0.01) as client:
        study = client.create_study("slow", {"x": (0, 1), "y": (-2, 2)}, initial_design=1)  # MCMC: slow
        study.ask_one().tell(0.5)  # the initial design needs no engine call
        before = asks_answered_503(client)
        with pytest.raises(ubo.ServiceUnavailableError) as caught:
            study.ask()
        assert caught.value.kind == "engine-timeout"
        assert asks_answered_503(client) == before + 1
        with pytest.raises(ubo.ServiceUnavailableError):
            study.ask(client_id="arm")
        assert asks_answered_503(client) == before + 1 + 3
        assert study.get_progress().pending == 0  # no trial was stored
