"""Shared pytest helpers for Kestrel's end-to-end tests."""

import itertools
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


# Ports handed to binaries come from below Linux's ephemeral range (32768-60999): a port taken
# with bind(0) and closed can be given to any process's next ephemeral socket (a pymavlink
# udpout, a plant's reply socket) before the binary binds it. Each xdist worker owns a slice,
# handed out in blocks of four because some programs bind beside their port (`sitl serve --port
# P` binds P + 1 for its control port).
_PORT_FIRST, _PORT_END, _PORT_BLOCK = 20000, 32000, 4


def _port_blocks():
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:]
    index = int(worker) if worker.isdigit() else 0
    workers = max(int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")), index + 1)
    span = (_PORT_END - _PORT_FIRST) // workers // _PORT_BLOCK * _PORT_BLOCK
    first = _PORT_FIRST + index * span
    # A run right after another (same worker numbers) starts elsewhere in the slice.
    start = (os.getpid() * _PORT_BLOCK) % span
    for k in itertools.count():
        yield first + (start + k * _PORT_BLOCK) % span


def _unheld(port: int) -> bool:
    for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


_BLOCKS = _port_blocks()


def free_port() -> int:
    """A port on 127.0.0.1 (UDP and TCP) that nothing holds, nor the port after it, and that no
    other socket of this machine is handed by the kernel meanwhile: for a binary to bind next."""
    for _ in range(10_000):
        port = next(_BLOCKS)
        if _unheld(port) and _unheld(port + 1):
            return port
    raise RuntimeError("no free port block left in this worker's slice")


free_udp_port = free_port
free_tcp_port = free_port
