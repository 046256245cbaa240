"""A minimal headless viser client (no browser): connects, reports a camera so the server counts it as a
connected tab, and drains everything the server sends. Used by ``bench serve`` (per-client push cost) and by
the server tests (several tabs, a tab vanishing mid-update)."""

from __future__ import annotations

import socket
import threading
import time

import msgspec.msgpack
import viser
from websockets.sync.client import ClientConnection, connect


def camera_message() -> bytes:
    """A ``ViewerCameraMessage`` as the browser sends it (msgpack dict with a ``type`` tag)."""
    return msgspec.msgpack.encode({
        "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (-1.5, -2.7, 1.45), "fov": 0.87,
        "near": 0.01, "far": 1000.0, "image_height": 480, "image_width": 640, "look_at": (1.1, 0.25, 0.1),
        "up_direction": (0.0, 0.0, 1.0),
    })


class HeadlessClient:
    """Receives on a daemon thread; ``bytes_received`` / ``frames_received`` count what arrived."""

    def __init__(self, port: int, host: str = "127.0.0.1"):
        self.ws: ClientConnection = connect(f"ws://{host}:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                                            max_size=None, open_timeout=10)
        self.ws.send(camera_message())
        self.bytes_received = 0
        self.frames_received = 0
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._drain, name="headless-client", daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        try:
            for msg in self.ws:
                self.bytes_received += len(msg)
                self.frames_received += 1
        except Exception:  # noqa: BLE001, S110 (the server closed the connection)
            pass
        finally:
            self.closed.set()

    def wait_frames(self, n: int, timeout_s: float = 10.0) -> bool:
        """Wait until at least ``n`` websocket frames arrived."""
        t0 = time.time()
        while self.frames_received < n and time.time() - t0 < timeout_s:
            time.sleep(0.02)
        return self.frames_received >= n

    def close(self) -> None:
        self.ws.close()
        self._thread.join(5.0)

    def drop(self) -> None:
        """Vanish without a closing handshake, like a browser tab that crashed or lost its network."""
        try:
            self.ws.socket.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.ws.socket.close()
        self._thread.join(5.0)
