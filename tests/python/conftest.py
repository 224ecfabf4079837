"""Shared pytest helpers for Kestrel's end-to-end tests."""

import os
import pathlib
import socket

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


def _bin_path(name: str) -> pathlib.Path:
    """Path of a built Kestrel binary: $KESTREL_BIN_DIR/name, default <repo>/target/release/name."""
    base = pathlib.Path(os.environ.get("KESTREL_BIN_DIR", REPO / "target" / "release"))
    path = base / name
    if not path.exists():
        pytest.fail(f"{path} is missing: build it (cargo build --release) or set KESTREL_BIN_DIR")
    return path


@pytest.fixture
def bin_path():
    """The function `bin_path(name)` -> pathlib.Path of a built binary."""
    return _bin_path


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing holds right now (for a binary to bind next)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
