"""Per-frame pose streaming for many scene nodes.

viser's public ``handle.position = ...`` setter runs ``np.allclose`` against the previous value before queueing
a message: ~0.15 ms per call, i.e. ~4 ms a frame for the Go2's 13 bodies x (position, orientation). The robot
moves every frame, so that check never saves a message. ``PoseWriter`` queues the same two messages directly
(~10x cheaper) when the installed viser exposes the internals it needs (checked once, at construction), and
falls back to the public setters otherwise.
"""

from __future__ import annotations

import numpy as np


class PoseWriter:
    def __init__(self, handles: list):
        self.handles = list(handles)
        self.fast = False
        try:
            from viser import _messages

            self._pos_msg, self._rot_msg = _messages.SetPositionMessage, _messages.SetOrientationMessage
            self._impls = [h._impl for h in self.handles]
            self._queues = [i.api._queue_scene_message for i in self._impls]
            for i in self._impls:  # the state the public setters keep in sync
                assert i.position.shape == (3,) and i.wxyz.shape == (4,)
            self._pos_msg("/probe", (0.0, 0.0, 0.0))
            self._rot_msg("/probe", (1.0, 0.0, 0.0, 0.0))
            self.fast = True
        except Exception:  # noqa: BLE001 (another viser version: use the public API)
            self.fast = False

    def write(self, positions: np.ndarray, quats: np.ndarray) -> None:
        """Set node k to ``positions[k]`` (3,) and ``quats[k]`` (4,) wxyz (unit); one message each."""
        if not self.fast:
            for h, p, q in zip(self.handles, positions, quats):
                h.position = p
                h.wxyz = q
            return
        for impl, queue, p, q in zip(self._impls, self._queues, positions.tolist(), quats.tolist()):
            impl.position[:] = p
            impl.wxyz[:] = q
            queue(self._pos_msg(impl.name, tuple(p)))
            queue(self._rot_msg(impl.name, tuple(q)))

    def write_positions(self, positions: np.ndarray) -> None:
        """Set node k's position to ``positions[k]`` (3,), orientation unchanged; one message each."""
        if not self.fast:
            for h, p in zip(self.handles, positions):
                h.position = p
            return
        for impl, queue, p in zip(self._impls, self._queues, positions.tolist()):
            impl.position[:] = p
            queue(self._pos_msg(impl.name, tuple(p)))


def widen_message_window(server, messages: int) -> bool:
    """Let one websocket message to a browser carry up to ``messages`` scene messages (viser's broadcast buffer sends
    at most 128 per websocket message; 1.1.1 has no public setting for it). One frame of the scene (13 body poses,
    96 hit markers, the following camera's offset, ...) is more than that; split in two, a browser may draw a frame
    between the halves, the robot from one step and the hits from the last. Returns whether it took effect."""
    try:
        buf = server._websock_server._broadcast_buffer
        buf.max_window_size = max(int(buf.max_window_size), int(messages))
        return True
    except AttributeError:  # another viser version
        return False
