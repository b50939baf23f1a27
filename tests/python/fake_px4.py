"""A pymavlink peer for the interop tests: plays PX4 ("vehicle") or QGroundControl ("gcs").

Binds UDP on 127.0.0.1 port 0, prints {"port": N} as its first stdout line, then one JSON event
per line as things happen. Exits when stdin closes (the test is done) or after the time limit.
"""
import json
import os
import select
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

role = sys.argv[1]
limit_s = float(sys.argv[2]) if len(sys.argv) > 2 else 30.0
ignore_first_commands = int(sys.argv[3]) if len(sys.argv) > 3 else 1
# Optional: a serial device (one end of a pty pair) instead of UDP.
device = sys.argv[4] if len(sys.argv) > 4 else None

sysid, compid = (1, 1) if role == "vehicle" else (250, 190)
if device:
    conn = mavutil.mavlink_connection(
        device, baud=57600, source_system=sysid, source_component=compid, dialect="common"
    )
    print(json.dumps({"port": 0, "device": device}), flush=True)
    fd = conn.port.fileno()
else:
    conn = mavutil.mavlink_connection(
        "udpin:127.0.0.1:0", source_system=sysid, source_component=compid, dialect="common"
    )
    print(json.dumps({"port": conn.port.getsockname()[1]}), flush=True)
    fd = conn.port


def event(name, **kw):
    kw["event"] = name
    print(json.dumps(kw), flush=True)


m = conn.mav
end = time.time() + limit_s
next_beat = 0.0
our_ts1 = None
seen = set()
commands = 0
while time.time() < end:
    r, _, _ = select.select([fd, sys.stdin], [], [], 0.05)
    if sys.stdin in r and not sys.stdin.readline():
        break
    now = time.time()
    peer_known = device or getattr(conn, "clients", None) or getattr(conn, "last_address", None)
    if peer_known and now >= next_beat:
        next_beat = now + 0.1
        if role == "vehicle":
            m.heartbeat_send(2, 12, 0x81 | 0x01, 0x00030000, 4)  # quad, PX4, POSCTL, active
        else:
            m.heartbeat_send(6, 8, 0, 0, 4)  # GCS
            m.param_request_list_send(1, 1)
        if role == "vehicle" and our_ts1 is None and "gcs_heartbeat" in seen:
            our_ts1 = time.monotonic_ns()
            m.timesync_send(0, our_ts1)
    while True:
        msg = conn.recv_msg()
        if msg is None:
            break
        t = msg.get_type()
        src = msg.get_srcSystem()
        if role == "vehicle":
            if t == "HEARTBEAT" and src == 255 and "gcs_heartbeat" not in seen:
                seen.add("gcs_heartbeat")
                event("gcs_heartbeat", type=msg.type, autopilot=msg.autopilot)
            elif t == "TIMESYNC" and msg.tc1 == 0:
                m.timesync_send(time.monotonic_ns(), msg.ts1)
            elif t == "TIMESYNC" and our_ts1 is not None and msg.ts1 == our_ts1:
                event("timesync_answered", ts1=msg.ts1, tc1=msg.tc1)
                our_ts1 = -1
            elif t == "COMMAND_LONG":
                commands += 1
                if commands <= ignore_first_commands:
                    event("command_ignored", command=msg.command, confirmation=msg.confirmation)
                else:
                    m.command_ack_send(msg.command, 0)
                    event("command_acked", command=msg.command, confirmation=msg.confirmation)
            elif src == 250 and t not in seen:
                seen.add(t)
                event("from_gcs", type=t)
        else:
            if src == 1 and t == "HEARTBEAT" and "vehicle_heartbeat" not in seen:
                seen.add("vehicle_heartbeat")
                event("vehicle_heartbeat", custom_mode=msg.custom_mode)
