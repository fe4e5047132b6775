#!/usr/bin/env bash
# The Python client's tests against the real server binary: a venv (target/python-venv, or
# $UBO_VENV), the package with its test extra (pytest, pandas), then pytest with UBO_BIN set
# (default: the repository's target/debug/ubo, which `cargo test --workspace` builds; build it
# with `cargo build --bin ubo` otherwise). Extra arguments go to pytest.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
venv="${UBO_VENV:-$repo/target/python-venv}"
export UBO_BIN="${UBO_BIN:-$repo/target/debug/ubo}"
python="${PYTHON:-python3}"

if [ ! -x "$UBO_BIN" ]; then
  echo "run-tests.sh: no ubo binary at $UBO_BIN; run 'cargo build --bin ubo' or set UBO_BIN" >&2
  exit 1
fi
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$here[test]"
cd "$here"
export PYTHONDONTWRITEBYTECODE=1
exec "$venv/bin/python" -m pytest -q -p no:cacheprovider "$@"
