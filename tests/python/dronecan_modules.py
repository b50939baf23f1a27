"""Plays a parcel drone's propulsion modules on a CAN bus through pydronecan's own SLCAN driver.

Usage: dronecan_modules.py PTY FIRST_NODE COUNT [RATE_HZ]

Opens PTY with pydronecan's SLCAN driver (which sends its set-up commands and waits for the far
end to answer them), then broadcasts, for every module, uavcan.equipment.power.BatteryInfo at
RATE_HZ (10 by default) and uavcan.protocol.NodeStatus at 1 Hz, encoded by pydronecan. Each
module starts healthy (4S at 3.95 V per cell, 80 %, 20 A).

stdin takes JSON lines: {"node": N, "cell_v": V} / {"node": N, "soc": S} / {"node": N, "flags": F}
change a module, {"node": N, "silent": true} stops it. Each is acknowledged on stdout with
{"event": "set", "node": N}, printed once the first broadcast with the new values was written.
The first line is {"event": "ready"}, once every module has been broadcast once. Exits when
stdin closes.
"""
import json
import os
import select
import sys
import time

import dronecan
from dronecan import transport
from dronecan.driver.common import CANFrame
from dronecan.driver.slcan import SLCAN

pty, first, count = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rate_hz = float(sys.argv[4]) if len(sys.argv) > 4 else 10.0

drv = SLCAN(pty, bitrate=1000000)
modules = {
    n: {"cell_v": 3.95, "soc": 80, "flags": 1, "silent": False, "tid": 0, "status_tid": 0}
    for n in range(first, first + count)
}
acks = []
start = time.monotonic()


def send(source, payload, tid, priority):
    t = transport.Transfer(
        transfer_id=tid, source_node_id=source, payload=payload, transfer_priority=priority
    )
    for f in t.to_frames():
        drv.send_frame(CANFrame(f.message_id, f.bytes, True))


def broadcast(n, m, with_status):
    info = dronecan.uavcan.equipment.power.BatteryInfo(
        temperature=303.15,
        voltage=4 * m["cell_v"],
        current=20.0,
        average_power_10sec=4 * m["cell_v"] * 20.0,
        remaining_capacity_wh=m["soc"] * 0.77,
        full_charge_capacity_wh=77.0,
        hours_to_full_charge=0.0,
        status_flags=m["flags"],
        state_of_health_pct=100,
        state_of_charge_pct=m["soc"],
        state_of_charge_pct_stdev=2,
        battery_id=0,
        model_instance_id=n,
    )
    info.model_name = "module %d" % n
    send(n, info, m["tid"], 16)
    m["tid"] = (m["tid"] + 1) % 32
    if with_status:
        status = dronecan.uavcan.protocol.NodeStatus(
            uptime_sec=int(time.monotonic() - start), health=0, mode=0, sub_mode=0,
            vendor_specific_status_code=0,
        )
        send(n, status, m["status_tid"], 31)
        m["status_tid"] = (m["status_tid"] + 1) % 32


period = 1.0 / rate_hz
next_round = time.monotonic()
rounds = 0
while True:
    r, _, _ = select.select([sys.stdin], [], [], max(0.0, next_round - time.monotonic()))
    if sys.stdin in r:
        line = sys.stdin.readline()
        if not line:
            break
        cmd = json.loads(line)
        m = modules[cmd["node"]]
        for k in ("cell_v", "soc", "flags", "silent"):
            if k in cmd:
                m[k] = cmd[k]
        acks.append(cmd["node"])
        continue
    with_status = rounds % max(1, int(round(rate_hz))) == 0
    for n, m in modules.items():
        if not m["silent"]:
            broadcast(n, m, with_status)
    rounds += 1
    if rounds == 1:
        print(json.dumps({"event": "ready"}), flush=True)
    for n in acks:
        print(json.dumps({"event": "set", "node": n}), flush=True)
    acks = []
    next_round += period
drv.close()
