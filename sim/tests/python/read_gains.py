"""Third-party reader of the gains database: Python's stdlib sqlite3 opens the file our Rust
code wrote and prints what it finds as JSON, which the Rust test compares with its own reading.

Usage: read_gains.py PATH
"""

import json
import sqlite3
import struct
import sys


def bits(x: float) -> int:
    """The IEEE-754 bit pattern, so the comparison is exact whatever the JSON float parser."""
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def main() -> None:
    con = sqlite3.connect(f"file:{sys.argv[1]}?mode=ro", uri=True)
    version = con.execute("PRAGMA user_version").fetchone()[0]
    meta = dict(con.execute("SELECT key, value FROM meta").fetchall())
    counts = dict(con.execute("SELECT status, count(*) FROM parcels GROUP BY status").fetchall())
    rows = con.execute(
        "SELECT length_mm, width_mm, height_mm, mass_g, modules, roll_p, roll_i, roll_d, "
        "pitch_p, stable FROM parcels WHERE status = 'tuned' ORDER BY 1, 2, 3, 4"
    ).fetchall()
    integrity = con.execute("PRAGMA integrity_check").fetchone()[0]
    print(
        json.dumps(
            {
                "user_version": version,
                "meta": meta,
                "counts": counts,
                "integrity": integrity,
                "tuned": [list(r[:5]) + [bits(v) for v in r[5:9]] + [r[9]] for r in rows],
            }
        )
    )


if __name__ == "__main__":
    main()
