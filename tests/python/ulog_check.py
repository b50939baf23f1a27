"""Reads a ULog with pyulog (the third-party parser) and prints one JSON line summarising it.

Usage: ulog_check.py FILE. The summary: the topics and their fields, sample counts, the hover
height (median vehicle_local_position z above 1.5 m with |vz| < 0.1 m/s), vehicle_status arming
states, battery_status instances, info keys, parameter count and logged strings. The Rust test
asserts on it; this script only reports (and exits non-zero if pyulog cannot parse the file).
"""
import json
import sys

from pyulog import ULog

path = sys.argv[1]
log = ULog(path)
topics = {}
for d in log.data_list:
    key = d.name if d.multi_id == 0 else f"{d.name}/{d.multi_id}"
    topics[key] = {
        "fields": [f.field_name for f in d.field_data],
        "samples": len(d.data["timestamp"]),
    }


def series(name, field):
    for d in log.data_list:
        if d.name == name and d.multi_id == 0:
            return list(d.data["timestamp"]), [float(x) for x in d.data[field]]
    return [], []


_, zs = series("vehicle_local_position", "z")
_, vzs = series("vehicle_local_position", "vz")
# Hovering: above 1.5 m and neither climbing nor descending (|vz| < 0.1 m/s).
hovering = sorted(z for z, vz in zip(zs, vzs) if z < -1.5 and abs(vz) < 0.1)
hover_z = hovering[len(hovering) // 2] if hovering else None
_, arming = series("vehicle_status", "arming_state")
_, nav = series("vehicle_status", "nav_state")
batteries = sorted(d.multi_id for d in log.data_list if d.name == "battery_status")
print(
    json.dumps(
        {
            "event": "ulog",
            "topics": topics,
            "hover_z": hover_z,
            "min_z": min(zs) if zs else None,
            "arming_states": sorted(set(int(a) for a in arming)),
            "nav_states": sorted(set(int(n) for n in nav)),
            "batteries": batteries,
            "info": {k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in log.msg_info_dict.items()},
            "params": len(log.initial_parameters),
            "strings": [m.message for m in log.logged_messages],
            "start_timestamp": log.start_timestamp,
            "last_timestamp": log.last_timestamp,
        }
    ),
    flush=True,
)
