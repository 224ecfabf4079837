#!/usr/bin/env bash
# Kestrel's whole test suite, from a fresh clone: builds the workspace, installs the Python
# MAVLink peers (pymavlink, MAVProxy, MAVSDK, pytest, pytest-xdist) and Selenium into ./.venv and
# Debian's chromium for the 3-D view's browser tests, then runs the
# Rust tests and the Python end-to-end tests. Usage: bash tests/run.sh
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== building release binaries and tests"
# Binaries and tests in one build: building them apart would compile the dependencies twice
# (dev-dependencies change the features they are built with).
cargo build --release --workspace --bins --tests

echo "== Python peers in .venv (pymavlink, MAVProxy, MAVSDK, pytest, pytest-xdist)"
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
if ! .venv/bin/python -c 'import pymavlink, MAVProxy, pytest, xdist, mavsdk_grpc, selenium' 2>/dev/null; then
  .venv/bin/pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
fi
# The 3-D view's browser tests: Debian's headless Chromium and its driver (tests/python/browser.py).
if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then
  echo "== Chromium for the 3-D view's browser tests"
  apt-get update -qq && apt-get install -y -qq chromium chromium-driver >/dev/null
fi

echo "== Rust tests"
cargo test --release --workspace

if compgen -G "tests/python/test_*.py" >/dev/null; then
  echo "== Python end-to-end tests"
  # Two workers: the flight tests mostly wait on vehicle time. Tests that start `sitl up` on
  # fixed instance numbers share an xdist group per set of instances, so two never hold the
  # same ports at once.
  .venv/bin/python -m pytest -q -n 2 --dist loadgroup tests/python
fi
