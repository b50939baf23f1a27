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
    # Per entity: whether its chunks are static, and one dict per row (timelines and components).
    statics = defaultdict(set)
    rows = defaultdict(list)
    reader = RrdReader(path)
    out = {"recordings": len(reader.recordings())}
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        statics[chunk.entity_path].add(chunk.is_static)
        columns = {}
        for timeline in TIMELINES:
            if timeline in names:
                columns[timeline] = plain(batch.column(timeline))
        for name, key in COMPONENTS.items():
            if name in names:
                columns[key] = plain(batch.column(name))
        for r in range(batch.num_rows):
            row = {timeline: None for timeline in TIMELINES} if not chunk.is_static else {}
            row.update({key: values[r] for key, values in columns.items()})
            rows[chunk.entity_path].append(row)
    entities = {}
    for entity, entity_rows in rows.items():
        # Chunks are flushed in no fixed order (the batcher splits rows by timeline set and
        # flushes on its own clock): rows go in capture-time order, ties in file order.
        entity_rows.sort(key=lambda row: (row.get("capture_time") is None, row.get("capture_time") or 0))
        e = {"rows": len(entity_rows), "static": sorted(statics[entity])}
        keys = [k for k in list(TIMELINES) + list(COMPONENTS.values()) if any(k in row for row in entity_rows)]
        for key in keys:
            e[key] = [row.get(key) for row in entity_rows]
        entities[entity] = e
    out["entities"] = entities
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
