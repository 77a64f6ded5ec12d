"""The live view's server settings and what a run says about where to look.

foxglove-sdk's WebSocket server speaks the Foxglove WebSocket protocol under the subprotocol name
``foxglove.sdk.v1`` only: its handshake answers HTTP 400 to a client that offers just the older
name ``foxglove.websocket.v1`` (the protocol is the same; the SDK has no option to accept the old
name). Current Foxglove and Lichtblick releases offer the new name; the console line says so.

The server advertises ``time`` (the log time of the latest message, so a client's clock follows
the drive's rather than its own).
"""
from __future__ import annotations

from pathlib import Path

from foxglove.websocket import Capability

from datasets.paths import PROJECT_ROOT

__all__ = ["CAPABILITIES", "SUBPROTOCOL", "live_url", "live_lines", "recording_line"]

SUBPROTOCOL = "foxglove.sdk.v1"
CAPABILITIES = [Capability.Time]
LAYOUT = PROJECT_ROOT / "layouts" / "inbc.json"


def live_url(host: str, port: int) -> str:
    """The address a Foxglove client opens (``ws://HOST:PORT``, IPv6 hosts in brackets)."""
    return f"ws://[{host}]:{port}" if ":" in host else f"ws://{host}:{port}"


def live_lines(host: str, port: int) -> list[str]:
    """What a run with ``--live`` prints once its server listens (``port``: the bound one)."""
    every = " (every interface: use this machine's address)" if host in ("0.0.0.0", "::") else ""
    return [f"live view: {live_url(host, port)}{every}; in Foxglove: Open connection > Foxglove WebSocket, "
            f"layout {LAYOUT}",
            f"live view: the server speaks subprotocol {SUBPROTOCOL} only; a client offering only "
            "foxglove.websocket.v1 (an older viewer) is refused with HTTP 400"]


def recording_line(path: Path) -> str:
    """What a recording run prints: the file to open and the layout."""
    return f"recording: {path}; in Foxglove: Open local file, layout {LAYOUT}"


def announce(sinks, say=None) -> None:
    """Print where to look: the live view's URL (with the port it bound) and the recording."""
    import sys

    say = say or (lambda line: print(f"[onboard] {line}", file=sys.stderr, flush=True))
    if sinks.server is not None:
        for line in live_lines(sinks.live_host, sinks.live_port):
            say(line)
    if sinks.paths:
        say(recording_line(sinks.paths[0]))
