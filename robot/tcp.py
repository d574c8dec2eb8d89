"""The accept loop the robot's two TCP servers share (commands in, telemetry out)."""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable


def accept_while(server: socket.socket, running: threading.Event,
                 on_client: Callable[[socket.socket, tuple], None]) -> None:
    """Accept clients on `server` (which has a timeout) while `running` is set; `on_client(conn, addr)`
    runs in this thread for each. Returns when `running` is cleared or the server socket is closed."""
    while running.is_set():
        try:
            conn, addr = server.accept()
        except TimeoutError:
            continue
        except OSError:
            return
        on_client(conn, addr)
