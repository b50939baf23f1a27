"""A third-party ground station for the log-download interop test: pymavlink flies the SITL
vehicle (arm, take off to 2 m, hover, land, wait for the disarm) and then downloads the flight's
log over MAVLink's log protocol, the way QGroundControl does: LOG_REQUEST_LIST, then
LOG_REQUEST_DATA for the whole file, re-requesting what is missing.

Usage: ulog_pymavlink_download.py VEHICLE_PORT OUT_FILE. One JSON event per stdout line
("armed", "airborne", "disarmed", "entries", "downloaded", or "error" with a reason).
"""
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

port = int(sys.argv[1])
out = sys.argv[2]
conn = mavutil.mavlink_connection(
    f"udpout:127.0.0.1:{port}", source_system=255, source_component=190, dialect="common"
)
m = conn.mav
LIMIT_S = 240.0
start = time.time()


def event(name, **kw):
    kw["event"] = name
    print(json.dumps(kw), flush=True)


def fail(reason):
    event("error", reason=reason)
    sys.exit(1)


def pump(want, timeout):
    """Heartbeats at 1 Hz while waiting for a message of type `want` (None: any)."""
    end = time.time() + timeout
    while time.time() < end:
        if time.time() - start > LIMIT_S:
            fail("time limit")
        msg = conn.recv_match(type=want, blocking=True, timeout=0.1)
        if msg is not None:
            return msg
    return None


def command(cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    for _ in range(20):
        m.command_long_send(1, 1, cmd, 0, *p)
        ack = pump("COMMAND_ACK", 0.5)
        if ack is not None and ack.command == cmd:
            return ack.result
    return None


m.heartbeat_send(6, 8, 0, 0, 4)
if pump("HEARTBEAT", 10) is None:
    fail("no heartbeat")
# Arming needs the estimator on vision: retry until accepted.
armed = False
for _ in range(60):
    if command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
        armed = True
        break
    pump("HEARTBEAT", 0.5)
if not armed:
    fail("arming refused")
event("armed")
if command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, 2.0) != 0:
    fail("takeoff refused")
# Hover: wait until 2 m is reached, then 3 s more of LOCAL_POSITION_NED.
while True:
    p = pump("LOCAL_POSITION_NED", 5)
    if p is None:
        fail("no position")
    if p.z < -1.9:
        break
event("airborne", z=p.z)
t0 = p.time_boot_ms
while True:
    p = pump("LOCAL_POSITION_NED", 5)
    if p is None or p.time_boot_ms - t0 > 3000:
        break
if command(mavutil.mavlink.MAV_CMD_NAV_LAND) != 0:
    fail("land refused")
while True:
    hb = pump("HEARTBEAT", 5)
    if hb is None:
        fail("no heartbeat while landing")
    if hb.get_srcSystem() == 1 and not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
        break
event("disarmed")

entries = {}
for _ in range(10):
    m.log_request_list_send(1, 1, 0, 0xFFFF)
    while True:
        e = pump("LOG_ENTRY", 0.5)
        if e is None:
            break
        entries[e.id] = e
        if len(entries) >= e.num_logs:
            break
    if entries:
        break
if not entries:
    fail("no LOG_ENTRY")
newest = entries[max(entries)]
event("entries", num_logs=newest.num_logs, id=newest.id, size=newest.size)
size = newest.size
data = bytearray(size)
have = [False] * ((size + 89) // 90)
rerequests = 0
while not all(have):
    first = have.index(False)
    last = first
    while last + 1 < len(have) and not have[last + 1]:
        last += 1
    ofs = first * 90
    count = min(size, (last + 1) * 90) - ofs
    m.log_request_data_send(1, 1, newest.id, ofs, count)
    while True:
        d = pump("LOG_DATA", 0.5)
        if d is None:
            rerequests += 1
            break
        if d.id != newest.id or d.count == 0:
            continue
        data[d.ofs : d.ofs + d.count] = bytes(d.data[: d.count])
        i = d.ofs // 90
        if i < len(have):
            have[i] = True
        if d.ofs + d.count >= ofs + count:
            break
m.log_request_end_send(1, 1)
with open(out, "wb") as f:
    f.write(data)
event("downloaded", size=len(data), rerequests=rerequests)
