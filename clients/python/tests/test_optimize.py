"""Study.optimize, a whole 2-D study run to its budget, and the example script."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Dict, List

import pytest

import ubo
from conftest import FAST, Server

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "grasp_like.py"


def bump(p: Dict[str, float]) -> float:
    return math.exp(-((p["x"] - 0.7) ** 2) / 0.05 - p["y"] ** 2 / 0.5)


def test_optimize_runs_n_trials_and_returns_best(study: ubo.Study) -> None:
    seen: List[ubo.Trial] = []
    best = study.optimize(bump, 8, callback=seen.append)
    assert len(seen) == 8 and all(t.state == "completed" for t in seen)
    assert best.observations == 8 and best.observed is not None and best.unscented is not None
    assert best.observed.value == pytest.approx(max(bump(t.params) for t in seen))
    assert study.get_progress().completed == 8 and study.progress.pending == 0


def test_optimize_tells_collisions(study: ubo.Study) -> None:
    def fn(p: Dict[str, float]) -> float:
        if p["x"] < 0.5:
            raise ubo.Collision(3)
        return bump(p)

    study.optimize(fn, 6)
    records = study.trials_as_records()
    assert len(records) == 6
    for r in records:
        assert r["outcome"] == ("collision" if r["params_x"] < 0.5 else "quality")
        assert r["contacts"] == (3 if r["params_x"] < 0.5 else None)


def test_optimize_fails_the_trial_and_stops_on_an_exception(study: ubo.Study) -> None:
    calls = []

    def fn(p: Dict[str, float]) -> float:
        calls.append(p)
        if len(calls) == 3:
            raise ValueError("simulator crashed")
        return bump(p)

    with pytest.raises(ValueError, match="simulator crashed"):
        study.optimize(fn, 10)
    trials = study.trials()
    assert [t.state for t in trials] == ["completed", "completed", "failed"]
    assert trials[2].outcome == ubo.Outcome.failed("ValueError: simulator crashed")


def test_optimize_goes_on_after_exceptions_it_is_told_to_catch(study: ubo.Study) -> None:
    def fn(p: Dict[str, float]) -> float:
        if p["y"] > 0:
            raise ArithmeticError("no grasp found")
        return bump(p)

    study.optimize(fn, 6, catch=ArithmeticError)
    trials = study.trials()
    assert len(trials) == 6
    assert [t.state for t in trials] == ["failed" if t.params["y"] > 0 else "completed" for t in trials]


def test_optimize_without_n_trials_runs_to_the_budget(client: ubo.Client) -> None:
    study = client.create_study("to-budget", {"x": (0, 1), "y": (-2, 2)}, budget=7, **FAST)
    best = study.optimize(bump, client_id="worker-1")
    p = study.get_progress()
    assert (p.completed, p.budget_left, p.finished) == (7, 0, True) and best.observations == 7
    assert {t.client_id for t in study.trials()} == {"worker-1"}
    assert study.optimize(bump, 3).observations == 7  # budget spent: nothing more to do
    unbounded = client.create_study("no-budget", {"x": (0, 1)}, hyperparameters={"mode": "map"})
    with pytest.raises(ValueError, match="budget"):
        unbounded.optimize(bump)


def test_optimize_resumes_the_trials_a_client_still_holds(study: ubo.Study) -> None:
    held = study.ask(2, client_id="robot")
    told: List[ubo.Trial] = []
    study.optimize(bump, 3, client_id="robot", callback=told.append)
    assert [t.id for t in told[:2]] == [t.id for t in held] and told[0].resumed
    assert [t.state for t in study.trials()] == ["completed"] * 3


def test_a_whole_2d_ubo_study_runs_to_completion(client: ubo.Client) -> None:
    """The paper's settings (MCMC hyperparameters, UEI, collision penalty), a small budget."""
    study = client.create_study(
        "full-2d", {"dx": (-30.0, 30.0), "dy": (-30.0, 30.0)}, initial_design=5, budget=20, seed=11,
    )
    assert study.settings["hyperparameters"]["mode"] == "mcmc"

    def quality(p: Dict[str, float]) -> float:
        if math.hypot(p["dx"] + 15, p["dy"] + 15) < 8:
            raise ubo.Collision(2)
        return math.exp(-((p["dx"] - 10) ** 2 + (p["dy"] - 5) ** 2) / 200)

    while True:
        try:
            trials = study.ask(2)
        except ubo.ConflictError as e:
            assert e.kind == "budget-exhausted"
            break
        for trial in trials:
            with trial:
                try:
                    trial.tell(quality(trial.params))
                except ubo.Collision as c:
                    trial.tell(collision=c.contacts)
    progress = study.get_progress()
    assert progress.finished and progress.completed == 20
    origins = [t.origin for t in study.trials()]
    assert origins[:5] == ["initial_design"] * 5 and set(origins[5:]) <= {"acquisition", "random"}
    trials = study.trials()
    points = {(t.params["dx"], t.params["dy"]) for t in trials}
    assert len(points) == 20  # no point handed out twice
    best = study.best()
    assert best.observed is not None and best.unscented is not None
    assert best.observed.value > 0.5  # found the bump
    targets = {t.id: t.target for t in trials}
    assert best.observed.value == max(v for v in targets.values() if v is not None)
    assert best.unscented.target == targets[best.unscented.trial_id]
    assert math.hypot(best.unscented.parameters["dx"] + 15, best.unscented.parameters["dy"] + 15) >= 8


def test_the_example_runs_and_prints_both_incumbents(server: Server) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("UBO_")}
    result = subprocess.run(
        [sys.executable, str(EXAMPLE), server.url], capture_output=True, text=True, timeout=120, env=env
    )
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "30 trials" in out and " collisions" in out, out
    lines = {line.split(":")[0].strip(): line for line in out.splitlines() if ":" in line}
    assert "observed best" in lines and "unscented best" in lines, out
    assert "quality" in lines["observed best"] and "u(x)" in lines["unscented best"]
    env["UBO_URL"] = server.url
    again = subprocess.run([sys.executable, str(EXAMPLE)], capture_output=True, text=True, timeout=120, env=env)
    assert again.returncode == 0 and "unscented best" in again.stdout, again.stderr
