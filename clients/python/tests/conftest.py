"""Fixtures: real ``ubo serve`` processes on free loopback ports, each with its own database.

The binary is ``$UBO_BIN`` (the suite fails when it is set and missing), else
``<repo>/target/debug/ubo`` (the suite's server tests are skipped when that is missing).
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterator, Optional

import httpx
import pytest

import ubo

REPO = Path(__file__).resolve().parents[3]
BOOTSTRAP_TOKEN = "ubo_" + "A" * 43

# Cheap engine settings for a debug binary: a fixed kernel, a short initial design.
FAST: Dict[str, Any] = {
    "hyperparameters": {"mode": "fixed", "length_scales": [0.3, 0.3], "signal_variance": 1.0},
    "initial_design": 5,
    "seed": 7,
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass
class Server:
    url: str
    process: "subprocess.Popen[bytes]"
    log: Path
    db: Path

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""


def start_server(binary: Path, workdir: Path, env: Optional[Dict[str, str]] = None) -> Server:
    """Starts ``ubo serve`` on a free loopback port and waits for ``/healthz``."""
    workdir.mkdir(parents=True, exist_ok=True)
    db, log = workdir / "ubo.db", workdir / "server.log"
    port = free_port()
    full_env = {k: v for k, v in os.environ.items() if not k.startswith("UBO_")}
    full_env.update(env or {})
    with open(log, "wb") as out:
        process = subprocess.Popen(
            [str(binary), "serve", "--addr", f"127.0.0.1:{port}", "--db", str(db)],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=full_env,
        )
    server = Server(url=f"http://127.0.0.1:{port}", process=process, log=log, db=db)
    deadline = time.monotonic() + 30
    while True:
        if process.poll() is not None:
            raise RuntimeError(f"ubo serve exited with {process.returncode}:\n{server.log_text()}")
        try:
            if httpx.get(f"{server.url}/healthz", timeout=1).status_code == 200:
                return server
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline:
            stop_server(server)
            raise RuntimeError(f"ubo serve never became healthy:\n{server.log_text()}")
        time.sleep(0.02)


def stop_server(server: Server) -> None:
    server.process.terminate()
    try:
        server.process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        server.process.kill()
        server.process.wait()


@pytest.fixture(scope="session")
def ubo_bin() -> Path:
    given = os.environ.get("UBO_BIN")
    if given:
        path = Path(given)
        if not (path.is_file() and os.access(path, os.X_OK)):
            pytest.fail(f"UBO_BIN={given} is not an executable file", pytrace=False)
        return path
    path = REPO / "target" / "debug" / "ubo"
    if not path.is_file():
        pytest.skip(f"no ubo binary: set UBO_BIN or build {path} (cargo build --bin ubo)")
    return path


@pytest.fixture(scope="session")
def server(ubo_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    s = start_server(ubo_bin, tmp_path_factory.mktemp("open"))
    yield s
    stop_server(s)


@pytest.fixture(scope="session")
def tokened_server(ubo_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    s = start_server(ubo_bin, tmp_path_factory.mktemp("tokened"), env={"UBO_BOOTSTRAP_TOKEN": BOOTSTRAP_TOKEN})
    yield s
    stop_server(s)


@pytest.fixture
def client(server: Server, monkeypatch: pytest.MonkeyPatch) -> Iterator[ubo.Client]:
    monkeypatch.delenv("UBO_TOKEN", raising=False)
    monkeypatch.delenv("UBO_URL", raising=False)
    with ubo.Client(server.url, timeout=60, retries=2, backoff=0.05) as c:
        yield c


@pytest.fixture
def study(client: ubo.Client, request: pytest.FixtureRequest) -> ubo.Study:
    """A fresh 2-D study with fast settings, named after the test."""
    return client.create_study(request.node.name, {"x": (0.0, 1.0), "y": (-2.0, 2.0)}, budget=30, **FAST)
