"""MAVSDK's ParamServer as a third-party autopilot stand-in for parameter uploads.

Usage: param_server.py GCS_PORT

MAVSDK runs in-process (from the wheel) as an autopilot component (system 1, component 1), holds
the parameters below with PX4's defaults, and connects to the ground station's UDP port on
127.0.0.1 (the Rust test binds it with port 0). Every change MAVSDK applies is reported as a
JSON line on stdout ({"event": "changed", "name", "type", "value"}); a line "dump" on stdin asks
for every parameter it holds ({"event": "params", "int": {...}, "float": {...}}). MAVSDK's own
log goes to stderr, so stdout stays JSON. Closing stdin ends the script.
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
from mavsdk.plugins.param_server.param_server import ParamServer  # noqa: E402

# PX4 v1.14 defaults (mc_rate_control_params.c, control_allocator module.yaml).
FLOATS = {
    "MC_ROLLRATE_P": 0.15,
    "MC_ROLLRATE_I": 0.2,
    "MC_ROLLRATE_D": 0.003,
    "MC_ROLLRATE_K": 1.0,
    "CA_ROTOR0_PX": 0.0,
}
INTS = {
    "CA_AIRFRAME": 0,
    "CA_ROTOR_COUNT": 0,
}

_lock = threading.Lock()


def emit(event, **fields):
    with _lock:
        _events.write(json.dumps({"event": event, **fields}) + "\n")
        _events.flush()


def main():
    port = int(sys.argv[1])
    config = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
    mavsdk = Mavsdk(config)
    server = ParamServer(mavsdk.server_component())
    for name, value in FLOATS.items():
        server.provide_param_float(name, value)
    for name, value in INTS.items():
        server.provide_param_int(name, value)

    def on_float(p, _ud):
        emit("changed", name=p.name, type="float", value=p.value)

    def on_int(p, _ud):
        emit("changed", name=p.name, type="int", value=p.value)

    server.subscribe_changed_param_float(on_float)
    server.subscribe_changed_param_int(on_int)
    result = mavsdk.add_any_connection(f"udpout://127.0.0.1:{port}")
    emit("ready", connection=str(result))
    for line in sys.stdin:
        if line.strip() == "dump":
            params = server.retrieve_all_params()
            emit(
                "params",
                int={p.name: p.value for p in params.int_params},
                float={p.name: p.value for p in params.float_params},
            )
    server.destroy()
    mavsdk.destroy()


if __name__ == "__main__":
    main()
