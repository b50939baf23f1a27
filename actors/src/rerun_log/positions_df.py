"""Reads the vehicle's positions out of an .rrd recording with rerun-sdk's dataframe API (a local
Rerun server on 127.0.0.1 and an OS-picked port hosting the file as a dataset, queried through
its DataFusion reader), for the Rerun logger's tests (actors/src/rerun_log/tests.rs,
tests/tests/replay.rs).

    positions_df.py FILE

Prints one JSON object: for `/world/position` (`Points3D:positions`) and `/world/vehicle`
(`Transform3D:translation`), the rows that hold a value, in `capture_time` order, as
{"capture_time": [ns since the epoch, ...], "values": [[x, y, z], ...]}.
"""

import json
import sys

import pyarrow as pa
import rerun as rr

COLUMNS = {
    "/world/position": "/world/position:Points3D:positions",
    "/world/vehicle": "/world/vehicle:Transform3D:translation",
}


def main(path):
    out = {}
    with rr.server.Server(host="127.0.0.1", datasets={"flight": [path]}) as server:
        dataset = server.client().get_dataset("flight")
        for entity, column in COLUMNS.items():
            df = dataset.filter_contents([entity]).reader(index="capture_time")
            table = df.to_arrow_table()
            if column not in table.column_names:
                out[entity] = {"capture_time": [], "values": []}
                continue
            times = table.column("capture_time").cast(pa.int64()).to_pylist()
            values = table.column(column).to_pylist()
            rows = sorted((t, v[0]) for t, v in zip(times, values) if v)
            out[entity] = {
                "capture_time": [t for t, _ in rows],
                "values": [v for _, v in rows],
            }
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
