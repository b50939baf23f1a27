"""MAVSDK's MissionRawServer as a third-party autopilot stand-in for mission uploads.

Usage: mission_raw_server.py GCS_PORT

MAVSDK runs as an autopilot component (system 1, component 1) and connects to the ground
station's UDP port on 127.0.0.1 (the Rust test binds it with port 0). Every mission it accepts and
every MISSION_CLEAR_ALL is reported as a JSON line on stdout; MAVSDK's own log lines go to
stderr, so stdout stays JSON. Closing stdin ends the script.
"""

import json
import os
import sys
import threading

# MAVSDK's C++ core logs to fd 1: keep a private handle on the real stdout for our events and
# send fd 1 to stderr before the library loads.
_events = os.fdopen(os.dup(1), "w", buffering=1)
os.dup2(2, 1)

from mavsdk.component_type import ComponentType  # noqa: E402
from mavsdk.mavsdk import Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.mission_raw_server.mission_raw_server import MissionRawServer  # noqa: E402

_lock = threading.Lock()


def emit(event, **fields):
    with _lock:
        _events.write(json.dumps({"event": event, **fields}) + "\n")
        _events.flush()


def main():
    port = int(sys.argv[1])
    config = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
    mavsdk = Mavsdk(config)
    result = mavsdk.add_any_connection(f"udpout://127.0.0.1:{port}")
    server = MissionRawServer(mavsdk.server_component())

    def on_mission(res, plan, _ud):
        emit(
            "incoming_mission",
            result=res.name,
            items=[
                {
                    "seq": it.seq,
                    "frame": it.frame,
                    "command": it.command,
                    "x": it.x,
                    "y": it.y,
                    "z": it.z,
                    "param2": it.param2,
                    "autocontinue": it.autocontinue,
                }
                for it in plan.mission_items
            ],
        )

    def on_clear(_data, _ud):
        emit("clear_all")

    server.subscribe_incoming_mission(on_mission)
    server.subscribe_clear_all(on_clear)
    emit("ready", connection=str(result))
    # Runs until the test closes stdin.
    sys.stdin.read()
    server.destroy()
    mavsdk.destroy()


if __name__ == "__main__":
    main()
