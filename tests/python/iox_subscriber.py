"""An iceoryx2 subscriber of the daemon's pose samples (actors/src/iox), written from the layout
documented in actors/src/iox/samples.rs, for tests/tests/iox.rs.

    iox_subscriber.py SERVICE COUNT HISTORY BUFFER MAX_SUBSCRIBERS MAX_PUBLISHERS

Opens (or creates, if the daemon has not yet) the publish-subscribe service SERVICE with the
daemon's settings and a payload type of the same name, size and alignment, then prints JSON
lines on stdout:
  {"event": "layout", "size": .., "align": .., "offsets": {field: offset}}
  {"event": "ready"}                      once the subscriber exists
  {"event": "pose", ...every field...}    COUNT times
  {"event": "done"}
It ends after COUNT samples, when stdin closes, or after 30 s without a sample.
"""

import ctypes
import json
import select
import sys
import time

import iceoryx2 as iox2


class PoseSample(ctypes.Structure):
    """actors/src/iox/samples.rs `PoseSample`: 96 bytes, align 8."""

    _fields_ = [
        ("capture_wall_ns", ctypes.c_uint64),  # 0: ns since the Unix epoch, camera mid-exposure
        ("capture_mono_ns", ctypes.c_uint64),  # 8: ns, daemon monotonic clock
        ("latency_ns", ctypes.c_uint64),  # 16: ns, arrival minus capture
        ("position_ned_m", ctypes.c_double * 3),  # 24: m, NED
        ("orientation_xyzw", ctypes.c_double * 4),  # 48: unit quaternion
        ("mean_error_m", ctypes.c_double),  # 80: m
        ("frame_number", ctypes.c_int32),  # 88
        ("body_id", ctypes.c_int32),  # 92
    ]

    @staticmethod
    def type_name() -> str:
        # The Rust type's `#[type_name(...)]`: iceoryx2 refuses a service of another name.
        return "parcelgcs::iox::PoseSample"


def emit(obj):
    print(json.dumps(obj), flush=True)


def main(service, count, history, buffer, max_subscribers, max_publishers):
    emit(
        {
            "event": "layout",
            "size": ctypes.sizeof(PoseSample),
            "align": ctypes.alignment(PoseSample),
            "offsets": {name: getattr(PoseSample, name).offset for name, _ in PoseSample._fields_},
        }
    )
    # Errors only: at warning level iceoryx2 reports that no config file was loaded.
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    svc = (
        node.service_builder(iox2.ServiceName.new(service))
        .publish_subscribe(PoseSample)
        .history_size(history)
        .subscriber_max_buffer_size(buffer)
        .max_subscribers(max_subscribers)
        .max_publishers(max_publishers)
        .enable_safe_overflow(True)
        .open_or_create()
    )
    subscriber = svc.subscriber_builder().create()
    emit({"event": "ready"})
    received = 0
    last = time.monotonic()
    while received < count:
        sample = subscriber.receive()
        if sample is None:
            if time.monotonic() - last > 30.0:
                emit({"event": "timeout", "received": received})
                return 1
            # Nothing queued: wait up to a millisecond for stdin to close (the test ending us)
            # rather than spin; iceoryx2 pub-sub has no wake-up of its own.
            ready, _, _ = select.select([sys.stdin], [], [], 0.001)
            if ready and not sys.stdin.readline():
                return 0
            continue
        p = sample.payload().contents
        emit(
            {
                "event": "pose",
                "capture_wall_ns": p.capture_wall_ns,
                "capture_mono_ns": p.capture_mono_ns,
                "latency_ns": p.latency_ns,
                "position_ned_m": list(p.position_ned_m),
                "orientation_xyzw": list(p.orientation_xyzw),
                "mean_error_m": p.mean_error_m,
                "frame_number": p.frame_number,
                "body_id": p.body_id,
            }
        )
        sample.delete()
        received += 1
        last = time.monotonic()
    emit({"event": "done"})
    return 0


if __name__ == "__main__":
    service, *numbers = sys.argv[1:]
    sys.exit(main(service, *map(int, numbers)))
