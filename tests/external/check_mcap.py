#!/usr/bin/env python3
"""The MCAP exports of `emgpipe export`, read by the official Python `mcap` reader.

    python3 tests/external/check_mcap.py <output root> [<more roots>...]

For each `<root>/export/mcap/**.mcap`: the reader opens it and its summary; the one channel's
messages are JSON with a `jsonschema` schema in the file; there is one message per row of the
Parquet table it came from (named by the file's `emgpipe.export` metadata), log times are the
rows' `time_s` in nanoseconds, and every number equals the table's value exactly (nulls and
non-finite values absent). Exits 1 on the first mismatch, naming the file.
"""
import json
import math
import pathlib
import sys

import pyarrow.parquet as pq
from mcap.reader import make_reader


def fail(path, message):
    print(f"FAIL {path}: {message}")
    sys.exit(1)


def check(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or len(summary.channels) != 1:
            fail(path, "expected a summary with one channel")
        (channel,) = summary.channels.values()
        schema = summary.schemas[channel.schema_id]
        if channel.message_encoding != "json" or schema.encoding != "jsonschema":
            fail(path, f"encodings {channel.message_encoding}/{schema.encoding}")
        properties = json.loads(schema.data)["properties"]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        source = pathlib.Path(metadata["emgpipe.export"]["source"])
        table = pq.read_table(source).to_pydict()
        if set(properties) != set(table):
            fail(path, f"schema properties {sorted(properties)} != columns {sorted(table)}")
        rows = len(table["time_s"])
        count = 0
        for _, _, message in reader.iter_messages():
            row = count
            count += 1
            if row >= rows:
                fail(path, f"more messages than the {rows} rows of {source}")
            if message.log_time != round(table["time_s"][row] * 1e9):
                fail(path, f"message {row}: log time {message.log_time}")
            decoded = json.loads(message.data)
            for name, values in table.items():
                v = values[row]
                present = v is not None and not (isinstance(v, float) and not math.isfinite(v))
                if present != (name in decoded) or (present and decoded[name] != v):
                    fail(path, f"message {row}, {name}: {decoded.get(name)!r} vs {v!r}")
        if count != rows:
            fail(path, f"{count} messages for {rows} rows of {source}")
        return count


def main(roots):
    files = [p for root in roots for p in sorted(pathlib.Path(root).glob("export/mcap/**/*.mcap"))]
    if not files:
        print(f"FAIL: no MCAP exports under {roots}")
        sys.exit(1)
    messages = sum(check(p) for p in files)
    import mcap

    print(
        f"ok: {len(files)} MCAP exports, {messages} messages, read by the official mcap "
        f"{getattr(mcap, '__version__', '')} reader, equal to their Parquet tables"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
