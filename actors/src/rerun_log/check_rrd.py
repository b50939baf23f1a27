"""Reads an .rrd recording with rerun-sdk (the Python SDK of the same Rerun version) and prints
what it holds as JSON, for the Rerun logger's tests (actors/src/rerun_log/tests.rs).

    check_rrd.py FILE

Per entity path: the number of rows, the `capture_time` of each row (ns since the epoch) and its
`flight_time` (ns since arming, null before), and the values of the components the tests look at
(translations, rotations, points, colours, labels, boxes, line strips, texts, levels, scalars). Read chunk by chunk with `rerun.experimental.RrdReader` and pyarrow.
"""

import json
import sys
from collections import defaultdict

import pyarrow as pa
from rerun.experimental import RrdReader

COMPONENTS = {
    "Transform3D:translation": "translation",
    "Transform3D:quaternion": "quaternion",
    "Points3D:positions": "points",
    "TextLog:text": "text",
    "TextLog:level": "level",
    "Scalars:scalars": "scalars",
    "ViewCoordinates:xyz": "view_coordinates",
    "Boxes3D:centers": "box_centers",
    "Boxes3D:half_sizes": "box_half_sizes",
    "Points3D:colors": "colors",
    "Points3D:labels": "labels",
    "LineStrips3D:strips": "strips",
    "LineStrips3D:colors": "strip_colors",
}
TIMELINES = ("capture_time", "flight_time")


def plain(column):
    if pa.types.is_timestamp(column.type) or pa.types.is_duration(column.type):
        column = column.cast(pa.int64())
    # Components are lists per row; the logger logs one instance per row: unwrap it.
    return [v[0] if isinstance(v, list) and len(v) == 1 else v for v in column.to_pylist()]


def main(path):
    entities = defaultdict(lambda: defaultdict(list))
    reader = RrdReader(path)
    out = {"recordings": len(reader.recordings())}
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        entity = entities[chunk.entity_path]
        entity["static"] = [chunk.is_static]
        names = batch.schema.names
        rows = batch.num_rows
        entity["rows"].append(rows)
        for timeline in TIMELINES:
            if timeline in names:
                entity[timeline].extend(plain(batch.column(timeline)))
            elif not chunk.is_static:
                # A chunk holds rows of one set of timelines: rows off this one are None, so the
                # lists stay aligned row by row with the other timelines.
                entity[timeline].extend([None] * rows)
        for name, key in COMPONENTS.items():
            if name in names:
                entity[key].extend(plain(batch.column(name)))
    out["entities"] = {
        path: {k: (sum(v) if k == "rows" else v) for k, v in e.items()} for path, e in entities.items()
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
