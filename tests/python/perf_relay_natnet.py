"""A mocap relay as a lab writes it when it skips ROS: OptiTrack's natnetsdk client receives
Motive's frames, pymavlink sends each rigid body's pose to the vehicle as ODOMETRY.

The comparison point of the performance report (tests/benches/report.rs) for the daemon's mocap
path. Unicast: natnetsdk connects from its command socket and Motive streams the frames there;
the client's own threads parse them and call the rigid-body listener, which sends ODOMETRY.

    perf_relay_natnet.py MOTIVE_IP COMMAND_PORT VEHICLE_IP:PORT RIGID_BODY_ID

Prints {"ready": true} once the client has sent NAT_CONNECT; runs until stdin closes.
"""

import json
import os
import sys

# ODOMETRY (id 331) exists only in MAVLink 2.
os.environ["MAVLINK20"] = "1"

from natnetsdk.NatNetClient import NatNetClient  # noqa: E402
from pymavlink import mavutil  # noqa: E402


def main():
    server, command_port, vehicle, body = sys.argv[1:5]
    body_id = int(body)
    mav = mavutil.mavlink_connection(
        "udpout:" + vehicle, source_system=255, source_component=190
    )
    # Unknown covariance, as MAVLink's ODOMETRY documents (first element NaN).
    cov = [float("nan")] + [0.0] * 20

    def on_body(new_id, pos, rot):
        if new_id != body_id:
            return
        # Motive y-up to NED as a lab script does it by hand: x forward, z up becomes -z.
        mav.mav.odometry_send(
            0,  # time_usec: the receipt time would go here; the bench matches by x
            1,  # MAV_FRAME_LOCAL_NED
            12,  # MAV_FRAME_BODY_FRD
            pos[0],
            pos[2],
            -pos[1],
            [rot[3], rot[0], rot[2], -rot[1]],
            float("nan"),
            float("nan"),
            float("nan"),
            float("nan"),
            float("nan"),
            float("nan"),
            cov,
            cov,
        )

    client = NatNetClient()
    client.set_server_address(server)
    client.set_client_address("127.0.0.1")
    client.set_use_multicast(False)
    client.command_port = int(command_port)
    # print_level 0: natnetsdk otherwise prints every 20th frame to stdout.
    client.set_print_level(0)
    client.rigid_body_listener = on_body
    if not client.run():
        print(json.dumps({"ready": False}), flush=True)
        return 1
    print(json.dumps({"ready": True}), flush=True)
    sys.stdin.read()
    client.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
