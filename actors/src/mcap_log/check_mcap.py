"""Reads an MCAP file with the reference Python `mcap` package and prints what it found as JSON.

Used by the MCAP logger's tests (actors/src/mcap_log/tests.rs), so the files are checked by a
reader that is not ours.

    check_mcap.py full FILE    seeking reader (chunk CRCs) and non-seeking reader (chunk and
                               data-section CRCs) over a finished file: summary, channels,
                               schemas, metadata, message counts, decoded positions
    check_mcap.py stream FILE  streaming record reader with CRC validation over a file that may
                               be cut short: the messages read before the first error, and it
"""

import json
import sys
from collections import Counter

from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader


def full(path):
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        stats = summary.statistics
        out["statistics"] = {
            "message_count": stats.message_count,
            "chunk_count": stats.chunk_count,
            "channel_count": stats.channel_count,
            "metadata_count": stats.metadata_count,
            "message_start_time": stats.message_start_time,
            "message_end_time": stats.message_end_time,
        }
        out["chunk_indexes"] = len(summary.chunk_indexes)
        out["compressions"] = sorted({c.compression for c in summary.chunk_indexes})
        by_topic = Counter()
        channels = {}
        positions = []
        poses = []
        log_times_ok = True
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic[channel.topic] += 1
            channels[channel.topic] = {
                "message_encoding": channel.message_encoding,
                "schema_name": schema.name,
                "schema_encoding": schema.encoding,
                "schema_is_json": isinstance(json.loads(schema.data), dict),
            }
            body = json.loads(message.data)
            if message.log_time != message.publish_time:
                log_times_ok = False
            if channel.topic == "/vehicle/local_position":
                positions.append([body["x_m"], body["y_m"], body["z_m"]])
            if channel.topic == "/vehicle/pose":
                p, o = body["pose"]["position"], body["pose"]["orientation"]
                poses.append([body["frame_id"], p["x"], p["y"], p["z"], o["x"], o["y"], o["z"], o["w"]])
        out["by_topic"] = by_topic
        out["channels"] = channels
        out["positions"] = positions
        out["poses"] = poses
        out["log_time_is_publish_time"] = log_times_ok
        out["metadata"] = [{"name": m.name, "metadata": m.metadata} for m in reader.iter_metadata()]
    with open(path, "rb") as f:
        count = 0
        for _ in NonSeekingReader(f, validate_crcs=True).iter_messages():
            count += 1
        out["non_seeking_messages"] = count
    return out


def stream(path):
    out = {"messages": 0, "chunks": 0, "by_topic": Counter(), "error": None, "crc_error": False}
    with open(path, "rb") as f:
        try:
            channels = {}
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Message):
                    out["messages"] += 1
                    out["by_topic"][channels.get(record.channel_id, "?")] += 1
                elif isinstance(record, Chunk):
                    out["chunks"] += 1
                elif hasattr(record, "topic") and hasattr(record, "id"):
                    channels[record.id] = record.topic
        except Exception as e:  # noqa: BLE001 - any failure is what the test wants to see
            out["error"] = type(e).__name__ + ": " + str(e)
            out["crc_error"] = "CRC" in type(e).__name__
    return out


if __name__ == "__main__":
    mode, path = sys.argv[1], sys.argv[2]
    print(json.dumps(full(path) if mode == "full" else stream(path)))
