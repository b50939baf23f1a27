"""A PX4-like parameter server written with pymavlink, the second third-party peer of the upload
tests: pymavlink's own MAVLink 2 codec, and PX4's rules (mavlink_parameters.cpp) for what it
answers.

Usage: param_server_pymavlink.py GCS_PORT

It is system 1, component 1 (an autopilot heartbeat once a second) and sends to the ground
station's UDP port on 127.0.0.1. PARAM_SET of a known name and the right type is stored and
echoed with PARAM_VALUE; a value outside the parameter's range is not stored and the current
value is echoed instead (what newer PX4 does for a value it does not allow); an unknown name or
the wrong type gets no answer (PX4 prints it on its own console only). PARAM_REQUEST_READ by
name answers known names. INT32 values travel byte-wise in the float field, as PX4 sends them.
A line "dump" on stdin prints {"event": "params", "values": {...}}; closing stdin ends it.
"""

import json
import os
import struct
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

MAV = mavutil.mavlink
# name -> [MAV_PARAM_TYPE, value, min, max] (PX4 v1.14 defaults and ranges).
PARAMS = {
    "MC_ROLLRATE_P": [MAV.MAV_PARAM_TYPE_REAL32, 0.15, 0.01, 0.5],
    "MC_ROLLRATE_D": [MAV.MAV_PARAM_TYPE_REAL32, 0.003, 0.0, 0.01],
    "CA_ROTOR_COUNT": [MAV.MAV_PARAM_TYPE_INT32, 0, 0, 12],
    "CA_AIRFRAME": [MAV.MAV_PARAM_TYPE_INT32, 0, 0, 15],
}
NAMES = sorted(PARAMS)
_lock = threading.Lock()


def emit(event, **fields):
    with _lock:
        sys.stdout.write(json.dumps({"event": event, **fields}) + "\n")
        sys.stdout.flush()


def wire(kind, value):
    """The float field of PARAM_VALUE: byte-wise for INT32."""
    if kind == MAV.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def unwire(kind, raw):
    if kind == MAV.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<i", struct.pack("<f", raw))[0]
    return raw


def send_value(conn, name):
    kind, value, _, _ = PARAMS[name]
    conn.mav.param_value_send(
        name.encode(), wire(kind, value), kind, len(NAMES), NAMES.index(name)
    )


def main():
    port = int(sys.argv[1])
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=1, source_component=1
    )
    done = threading.Event()

    def read_stdin():
        for line in sys.stdin:
            if line.strip() == "dump":
                with _lock:
                    values = {n: PARAMS[n][1] for n in NAMES}
                emit("params", values=values)
        done.set()

    threading.Thread(target=read_stdin, daemon=True).start()
    emit("ready")
    next_heartbeat = 0.0
    while not done.is_set():
        now = time.monotonic()
        if now >= next_heartbeat:
            conn.mav.heartbeat_send(
                MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_PX4, 0, 0, MAV.MAV_STATE_STANDBY
            )
            next_heartbeat = now + 1.0
        msg = conn.recv_match(type=["PARAM_SET", "PARAM_REQUEST_READ"], blocking=True, timeout=0.1)
        if msg is None:
            continue
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
        if name not in PARAMS:
            continue
        if msg.get_type() == "PARAM_REQUEST_READ":
            send_value(conn, name)
            continue
        kind, _, lo, hi = PARAMS[name]
        if msg.param_type != kind:
            continue
        value = unwire(kind, msg.param_value)
        if lo <= value <= hi:
            with _lock:
                PARAMS[name][1] = value
        send_value(conn, name)


if __name__ == "__main__":
    main()
