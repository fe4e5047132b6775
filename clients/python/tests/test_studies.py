"""Every call of Client, Study and Trial against a real ``ubo serve``, and the error mapping."""

from __future__ import annotations

import math
from datetime import datetime, timedelta, timezone
from typing import Any, Dict, List

import pytest

import ubo
import ubo.study
from conftest import FAST


def test_operations(client: ubo.Client) -> None:
    assert client.health() == {"status": "ok"}
    assert "ubo_http_requests_total" in client.metrics()
    assert "/v1/studies/{study_id}/ask" in client.openapi()["paths"]


def test_create_study_takes_every_parameter_form_and_passes_settings_through(client: ubo.Client) -> None:
    forms: List[Any] = [
        [ubo.Parameter("dx", -40, 40), ubo.Parameter("dy", -10, 10)],
        [{"name": "dx", "low": -40, "high": 40}, {"name": "dy", "low": -10, "high": 10}],
        {"dx": (-40, 40), "dy": (-10, 10)},
    ]
    for parameters in forms:
        study = client.create_study(
            "forms", parameters, strategy="bo", lease_seconds=90, budget=3, input_noise=[0.01, 0.02],
            collision_penalty={"enabled": True, "lambda": 0.5}, metadata={"object": "mug"}, seed=3,
        )
        assert study.parameters == [ubo.Parameter("dx", -40.0, 40.0), ubo.Parameter("dy", -10.0, 10.0)]
        assert study.parameter_names == ["dx", "dy"]
        assert (study.strategy, study.lease_seconds, study.metadata) == ("bo", 90, {"object": "mug"})
        assert study.settings["input_noise"] == [0.01, 0.02]
        assert study.settings["collision_penalty"]["lambda"] == 0.5
        assert study.settings["seed"] == 3
        assert study.progress.budget == study.progress.budget_left == 3
        assert isinstance(study.created_at, datetime) and study.created_at.tzinfo is not None
        again = client.study(study.id)
        assert (again.id, again.name, again.settings) == (study.id, "forms", study.settings)


def test_studies_reads_every_page(client: ubo.Client, monkeypatch: pytest.MonkeyPatch) -> None:
    made = {client.create_study(f"page-{i}", {"x": (0, 1)}).id for i in range(3)}
    monkeypatch.setattr(ubo.study, "PAGE_LIMIT", 2)
    ids = [s.id for s in client.studies()]
    assert made <= set(ids)
    assert ids == sorted(ids) and len(ids) == len(set(ids))


def test_delete_then_not_found(client: ubo.Client) -> None:
    study = client.create_study("doomed", {"x": (0, 1)})
    study.delete()
    with pytest.raises(ubo.NotFoundError) as caught:
        client.study(study.id)
    e = caught.value
    assert (e.status, e.kind, e.type, e.title) == (404, "study-not-found", "/problems/study-not-found", "Study not found")
    assert e.instance == f"/v1/studies/{study.id}"
    assert e.body["status"] == 404 and str(study.id) in e.detail
    with pytest.raises(ubo.NotFoundError):
        study.delete()


def test_ask_gives_pending_leased_trials_in_the_users_units(study: ubo.Study) -> None:
    trials = study.ask(3)
    assert len({t.id for t in trials}) == 3
    now = datetime.now(timezone.utc)
    for i, t in enumerate(trials):
        assert (t.state, t.origin, t.design_index, t.study_id, t.resumed) == ("pending", "initial_design", i, study.id, False)
        assert set(t.params) == {"x", "y"} and t.params is t.parameters
        assert 0 <= t.params["x"] <= 1 and -2 <= t.params["y"] <= 2
        assert math.isclose(t.unit[1], (t.params["y"] + 2) / 4, abs_tol=1e-12)
        assert t.outcome is None and t.target is None and t.quality is None
        assert t.lease_expires_at is not None and t.created_at is not None
        assert t.lease_expires_at - t.created_at == timedelta(seconds=study.lease_seconds)
        assert abs((t.created_at - now).total_seconds()) < 60
    assert study.get_progress().pending == 3 and study.progress.asked == 3


def test_ask_with_client_id_gives_back_the_clients_unfinished_trials(study: ubo.Study) -> None:
    first = study.ask(2, client_id="arm-1")
    again = study.ask(2, client_id="arm-1")
    assert [t.id for t in again] == [t.id for t in first] and all(t.resumed for t in again)
    assert all(t.client_id == "arm-1" for t in again)
    other = study.ask(1, client_id="arm-2")
    assert other[0].id not in {t.id for t in first} and not other[0].resumed
    for t in first:
        t.tell(0.1)
    assert not study.ask(1, client_id="arm-1")[0].resumed


def test_tells_and_their_outcomes(study: ubo.Study) -> None:
    good, hit, broken, dropped = study.ask(4)
    assert good.tell(0.42) is good
    assert (good.state, good.quality, good.target, good.lease_expires_at) == ("completed", 0.42, 0.42, None)
    assert good.outcome == ubo.Outcome.quality(0.42) and good.finished_at is not None
    hit.tell(collision=3)
    assert hit.state == "completed" and hit.outcome == ubo.Outcome("collision", contacts=3)
    assert hit.target is not None and hit.target < 0.42  # penalised below the qualities seen
    broken.fail("IK had no solution")
    assert (broken.state, broken.outcome, broken.target) == ("failed", ubo.Outcome.failed("IK had no solution"), None)
    dropped.abandon()
    assert dropped.state == "abandoned"
    p = study.get_progress()
    assert (p.completed, p.failed, p.abandoned, p.pending, p.asked) == (2, 1, 1, 0, 4)
    assert p.budget_left == 30 - 3  # abandoned trials go back to the budget
    assert good.refresh().quality == 0.42
    with pytest.raises(TypeError):
        good.tell()
    with pytest.raises(TypeError):
        good.tell(0.1, collision=1)


def test_telling_the_same_outcome_twice_is_accepted_and_a_different_one_conflicts(study: ubo.Study) -> None:
    trial = study.ask_one()
    first = trial.tell(0.5).finished_at
    assert trial.tell(0.5).finished_at == first
    with pytest.raises(ubo.ConflictError) as caught:
        trial.tell(0.7)
    e = caught.value
    assert (e.status, e.kind, e.title) == (409, "outcome-conflict", "Trial already told")
    assert '"value":0.5' in e.detail and e.instance == f"/v1/studies/{study.id}/trials/{trial.id}/tell"
    with pytest.raises(ubo.ProblemError):
        trial.abandon()
    assert trial.refresh().quality == 0.5


def test_invalid_values_raise_422_with_json_pointers(client: ubo.Client, study: ubo.Study) -> None:
    with pytest.raises(ubo.InvalidRequestError) as caught:
        study.ask(0)
    e = caught.value
    assert (e.status, e.kind) == (422, "invalid-request")
    assert [x.pointer for x in e.errors] == ["/count"] and "between 1 and 64" in e.errors[0].detail
    with pytest.raises(ubo.InvalidRequestError) as caught:
        study.ask_one().tell(1e101)
    assert [x.pointer for x in caught.value.errors] == ["/outcome/value"]
    with pytest.raises(ubo.InvalidRequestError) as caught:
        client.create_study("bad", {"x": (0, 1)}, lease_seconds=0, bogus=1)
    assert {x.pointer for x in caught.value.errors} <= {"/lease_seconds", "/bogus"} and caught.value.errors
    with pytest.raises(ubo.InvalidRequestError) as caught:
        study.import_trial({"x": 3.0, "y": 0.0}, 0.5)
    assert [(x.pointer, x.detail) for x in caught.value.errors] == [("/parameters/x", "parameter 'x' = 3 is outside [0, 1]")]
    assert "/parameters/x" in str(caught.value)


def test_trial_not_found(study: ubo.Study) -> None:
    with pytest.raises(ubo.NotFoundError) as caught:
        study.trial(10**12)
    assert caught.value.kind == "trial-not-found"


def test_budget_exhausted(client: ubo.Client) -> None:
    study = client.create_study("small", {"x": (0, 1)}, budget=2, **dict(FAST, hyperparameters={"mode": "map"}))
    study.ask(2)
    with pytest.raises(ubo.ConflictError) as caught:
        study.ask()
    assert caught.value.kind == "budget-exhausted"


def test_import_trial(study: ubo.Study) -> None:
    imported = study.import_trial({"x": 0.25, "y": 1.0}, 0.9)
    assert (imported.origin, imported.state, imported.quality) == ("imported", "completed", 0.9)
    assert imported.params == {"x": 0.25, "y": 1.0}
    hit = study.import_trial({"x": 0.5, "y": 0.0}, collision=2)
    assert hit.outcome == ubo.Outcome.collision(2)
    failed = study.import_trial({"x": 0.6, "y": 0.0}, outcome=ubo.Outcome.failed("no IK"))
    assert failed.state == "failed"
    p = study.get_progress()
    assert (p.total, p.asked, p.completed) == (3, 0, 2)
    with pytest.raises(TypeError):
        study.import_trial({"x": 0.5, "y": 0.0})


def test_best_and_predict(study: ubo.Study, monkeypatch: pytest.MonkeyPatch) -> None:
    best = study.best()
    assert (best.strategy, best.observations, best.observed, best.unscented, best.recommended) == ("ubo", 0, None, None, None)
    with pytest.raises(ubo.ConflictError) as caught:
        study.predict([{"x": 0.5, "y": 0.0}])
    assert caught.value.kind == "no-observations"
    for trial in study.ask(5):
        trial.tell(1.0 - (trial.params["x"] - 0.5) ** 2 - (trial.params["y"] / 4) ** 2)
    best = study.best()
    told = {t.id: t for t in study.trials("completed")}
    assert best.observations == 5 and best.observed is not None and best.unscented is not None
    assert best.observed.value == best.observed.target == max(t.target or -1 for t in told.values())
    assert best.observed.parameters == told[best.observed.trial_id].params
    assert best.unscented.trial_id in told and best.unscented.value <= best.unscented.target + 1.0
    assert best.recommended is best.unscented
    points = [{"x": i / 4, "y": 0.0} for i in range(5)]
    monkeypatch.setattr(ubo.study, "MAX_PREDICT_POINTS", 2)  # three requests
    predictions = study.predict(points)
    assert [p.parameters for p in predictions] == points
    assert all(p.std >= 0 and p.ei >= 0 and p.uei >= 0 for p in predictions)
    assert [p.unit[0] for p in predictions] == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert study.predict([]) == []
    with pytest.raises(ubo.InvalidRequestError) as caught2:
        study.predict([{"x": 0.5}])
    assert [x.pointer for x in caught2.value.errors] == ["/points/0/y"]


def test_trials_lists_every_page_and_filters_by_state(study: ubo.Study, monkeypatch: pytest.MonkeyPatch) -> None:
    trials = study.ask(5)
    trials[0].tell(0.3)
    trials[1].fail("x")
    monkeypatch.setattr(ubo.study, "PAGE_LIMIT", 2)
    assert [t.id for t in study.trials()] == [t.id for t in trials]
    assert [t.id for t in study.trials("pending")] == [t.id for t in trials[2:]]
    assert [t.id for t in study.trials(state="failed")] == [trials[1].id]
    assert study.trials("expired") == []
    assert study.trial(trials[0].id).quality == 0.3
    with pytest.raises(ValueError):
        study.trials("done")


def test_heartbeat_extends_the_lease(study: ubo.Study) -> None:
    trial = study.ask_one()
    before = trial.lease_expires_at
    assert before is not None
    after = trial.heartbeat().lease_expires_at
    assert after is not None and after > before
    trial.tell(0.1)
    with pytest.raises(ubo.ConflictError) as caught:
        trial.heartbeat()
    assert caught.value.kind == "trial-finished"  # told: not an expiry


def test_refresh(client: ubo.Client, study: ubo.Study) -> None:
    study.ask(2)
    assert study.progress.pending == 0
    assert study.refresh() is study and study.progress.pending == 2


def test_records_and_dataframe(study: ubo.Study) -> None:
    a, b, c = study.ask(3)
    a.tell(0.5)
    b.tell(collision=2)
    records = study.trials_as_records()
    assert [r["id"] for r in records] == [a.id, b.id, c.id]
    first: Dict[str, Any] = records[0]
    assert list(first)[:8] == ["id", "study_id", "state", "origin", "design_index", "client_id", "params_x", "params_y"]
    assert (first["params_x"], first["params_y"]) == (a.params["x"], a.params["y"])
    assert (first["state"], first["outcome"], first["quality"], first["target"]) == ("completed", "quality", 0.5, 0.5)
    assert (records[1]["outcome"], records[1]["contacts"], records[1]["quality"]) == ("collision", 2, None)
    assert (records[2]["state"], records[2]["outcome"], records[2]["finished_at"]) == ("pending", None, None)
    assert [r["id"] for r in study.trials_as_records("pending")] == [c.id]
    pandas = pytest.importorskip("pandas")
    frame = study.trials_dataframe()
    assert len(frame) == 3 and list(frame["id"]) == [a.id, b.id, c.id]
    assert frame.loc[0, "params_x"] == a.params["x"] and frame.loc[1, "contacts"] == 2
    assert str(frame["created_at"].dtype).startswith("datetime64") and pandas.isna(frame.loc[2, "finished_at"])
    assert list(study.trials_dataframe("completed")["id"]) == [a.id, b.id]


def test_dataframe_without_pandas_says_how_to_get_it(study: ubo.Study, monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_pandas(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "pandas":
            raise ImportError("No module named 'pandas'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pandas)
    with pytest.raises(ImportError, match=r"pip install 'ubo-client\[pandas\]'"):
        study.trials_dataframe()


def test_numpy_numbers_are_numbers(study: ubo.Study) -> None:
    """A robot's measurements and points often come as numpy scalars: they are told, imported
    and predicted as Python's own numbers (a numpy quality was once refused after the grasp
    was evaluated, and the trial abandoned)."""
    np = pytest.importorskip("numpy")
    best = study.optimize(lambda p: np.float32(p["x"] * 0.1), n_trials=1)
    assert best.observed is not None and isinstance(best.observed.value, float)
    hit, measured = study.ask(2)
    hit.tell(collision=np.int64(2))
    assert hit.outcome == ubo.Outcome.collision(2)
    measured.tell(np.float64(0.25))
    assert measured.quality == 0.25
    assert ubo.Collision(np.int32(3)).contacts == 3
    imported = study.import_trial({"x": np.float32(0.5), "y": np.int64(1)}, np.float32(0.75))
    assert (imported.params, imported.quality) == ({"x": 0.5, "y": 1.0}, 0.75)
    assert len(study.predict([{"x": np.float64(0.1), "y": np.float32(0.2)}])) == 1
    with pytest.raises(TypeError):
        ubo.Outcome.quality(np.bool_(True))
    with pytest.raises(ValueError):
        ubo.Outcome.collision(np.int64(-1))
