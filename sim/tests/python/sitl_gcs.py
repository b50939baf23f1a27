"""pymavlink as the ground station against parcelgcs-sim's SITL vehicle.

Usage: sitl_gcs.py PORT. Talks MAVLink 2 to 127.0.0.1:PORT and checks, in order: heartbeat and
PX4 mode encoding, PARAM read/set/list, arming, a refused OFFBOARD switch without proof of life,
takeoff, an accepted OFFBOARD switch after streaming setpoints, a 1 m box, a mission upload and
download with the mission protocol, landing and auto-disarm. Prints one line per step and exits
non-zero on the first failure. Every wait is bounded.
"""

import os
import struct
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

PORT = int(sys.argv[1])
m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{PORT}", source_system=255, source_component=190)
mav = m.mav
last_hb = [0.0]


def step(name):
    print(f"ok: {name}", flush=True)


def fail(why):
    print(f"FAIL: {why}", flush=True)
    sys.exit(1)


def pump_heartbeat():
    now = time.monotonic()
    if now - last_hb[0] > 0.5:
        mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        last_hb[0] = now


def wait(pred_type, pred=lambda msg: True, timeout=10.0, what=None, tick=None):
    """Receive until a message of type pred_type satisfies pred."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        pump_heartbeat()
        if tick:
            tick()
        msg = m.recv_match(type=pred_type, blocking=True, timeout=0.005)
        if msg is not None and pred(msg):
            return msg
    fail(f"timed out waiting for {what or pred_type}")


def command(cmd, *params, expect=mavutil.mavlink.MAV_RESULT_ACCEPTED):
    p = list(params) + [0.0] * (7 - len(params))
    mav.command_long_send(1, 1, cmd, 0, *p)
    ack = wait("COMMAND_ACK", lambda a: a.command == cmd, what=f"ack of {cmd}")
    if ack.result != expect:
        fail(f"command {cmd} answered {ack.result}, expected {expect}")
    return ack


def set_mode(main, sub=0, expect=mavutil.mavlink.MAV_RESULT_ACCEPTED):
    command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(main), float(sub), expect=expect)


# 1. Heartbeat with PX4's encoding.
pump_heartbeat()
hb = wait("HEARTBEAT", lambda h: h.get_srcSystem() == 1, what="vehicle heartbeat")
if hb.autopilot != mavutil.mavlink.MAV_AUTOPILOT_PX4:
    fail(f"autopilot {hb.autopilot}")
if not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
    fail("custom mode flag missing")
if hb.type != mavutil.mavlink.MAV_TYPE_OCTOROTOR:
    fail(f"vehicle type {hb.type} for an 8-rotor drone")
step(f"heartbeat px4 custom_mode=0x{hb.custom_mode:08x}")

# 2. Parameters.
mav.param_request_read_send(1, 1, b"MPC_XY_P", -1)
pv = wait("PARAM_VALUE", lambda p: p.param_id == "MPC_XY_P")
if abs(pv.param_value - 0.95) > 1e-6:
    fail(f"MPC_XY_P = {pv.param_value}")
mav.param_set_send(1, 1, b"MC_ROLLRATE_P", 0.17, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
pv = wait("PARAM_VALUE", lambda p: p.param_id == "MC_ROLLRATE_P")
if abs(pv.param_value - 0.17) > 1e-6:
    fail(f"MC_ROLLRATE_P set to {pv.param_value}")
# INT32 parameters travel byte-wise (PX4's PARAM_ENCODE_BYTEWISE).
as_float = struct.unpack("<f", struct.pack("<i", 4))[0]
mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", as_float, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
pv = wait("PARAM_VALUE", lambda p: p.param_id == "COM_OBL_RC_ACT")
if struct.unpack("<i", struct.pack("<f", pv.param_value))[0] != 4:
    fail("COM_OBL_RC_ACT did not read back as 4")
mav.param_request_list_send(1, 1)
seen = {}
first = wait("PARAM_VALUE", what="param list")
count = first.param_count
seen[first.param_index] = first.param_id
end = time.monotonic() + 10
while len(seen) < count and time.monotonic() < end:
    p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
    if p is not None:
        seen[p.param_index] = p.param_id
if len(seen) != count:
    fail(f"param list gave {len(seen)} of {count}")
if "CA_ROTOR7_PX" not in seen.values():
    fail("control-allocation geometry missing from the list")
step(f"params: read, set float and int32, list of {count}")

# 3. Wait for a valid local position, arm.
wait("LOCAL_POSITION_NED", what="local position", timeout=10)
time.sleep(0.2)
command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
wait("HEARTBEAT", lambda h: h.get_srcSystem() == 1 and h.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, what="armed heartbeat")
step("armed")

# 4. Offboard without proof of life is refused.
set_mode(6, 0, expect=mavutil.mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
step("offboard refused without setpoints")

# 5. Takeoff.
command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, 2.0)
lp = wait("LOCAL_POSITION_NED", lambda p: p.z < -1.9, timeout=20, what="2 m altitude")
z = lp.z
step(f"took off to z={z:.2f}")

# 6. Offboard after streaming, fly a box.
target = [0.0, 0.0, z]
last_sp = [0.0]


def stream():
    now = time.monotonic()
    # 100 Hz wall: the vehicle runs 5x faster, so this is 20 Hz of simulated time, well
    # above PX4's 2 Hz proof-of-life threshold.
    if now - last_sp[0] > 0.01:
        mav.set_position_target_local_ned_send(
            0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0b1101_1111_1000,
            target[0], target[1], target[2], 0, 0, 0, 0, 0, 0, 0, 0)  # position only, yaw ignored
        last_sp[0] = now


end = time.monotonic() + 1.0
while time.monotonic() < end:
    stream()
    pump_heartbeat()
    m.recv_match(blocking=True, timeout=0.005)
set_mode(6, 0)
step("offboard accepted after streaming setpoints")
for corner in [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]:
    target[0], target[1] = corner
    wait("LOCAL_POSITION_NED",
         lambda p: abs(p.x - target[0]) < 0.15 and abs(p.y - target[1]) < 0.15,
         timeout=20, what=f"corner {corner}", tick=stream)
step("flew a 1 m box in offboard")

# 7. Mission upload and download.
items = [
    (mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, 0.5, 0.5, z),
    (mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, 0.5, -0.5, z),
    (mavutil.mavlink.MAV_CMD_NAV_LAND, 0.5, -0.5, 0.0),
]
mav.mission_count_send(1, 1, len(items), mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
while True:
    r = wait(["MISSION_REQUEST_INT", "MISSION_ACK"], what="mission request", tick=stream)
    if r.get_type() == "MISSION_ACK":
        if r.type != mavutil.mavlink.MAV_MISSION_ACCEPTED:
            fail(f"mission refused: {r.type}")
        break
    cmd, x, y, zz = items[r.seq]
    mav.mission_item_int_send(1, 1, r.seq, mavutil.mavlink.MAV_FRAME_LOCAL_NED, cmd, 0, 1,
                              0, 0.2, 0, 0, int(x * 1e4), int(y * 1e4), zz,
                              mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
mav.mission_request_list_send(1, 1, mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
mc = wait("MISSION_COUNT", what="mission count", tick=stream)
if mc.count != len(items):
    fail(f"downloaded count {mc.count}")
for seq in range(mc.count):
    mav.mission_request_int_send(1, 1, seq, mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
    it = wait("MISSION_ITEM_INT", lambda i: i.seq == seq, tick=stream)
    if it.command != items[seq][0] or it.x != int(items[seq][1] * 1e4):
        fail(f"item {seq} came back as {it}")
mav.mission_ack_send(1, 1, mavutil.mavlink.MAV_MISSION_ACCEPTED, mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
step("mission uploaded and downloaded")

# 8. Fly it: AUTO.MISSION (4, 4); the last item lands and the vehicle disarms.
set_mode(4, 4)
wait("MISSION_ITEM_REACHED", lambda r: r.seq == 1, timeout=30, what="waypoint 1 reached")
wait("HEARTBEAT", lambda h: h.get_srcSystem() == 1 and not h.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
     timeout=40, what="disarmed after the mission's landing")
step("mission flown, landed and disarmed")
print("GCS DONE", flush=True)
