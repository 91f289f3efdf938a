#!/usr/bin/env python3
"""Every Parquet file emgpipe wrote under an output root, read by two independent readers.

    python3 tests/external/check_parquet.py <output root> [<more roots>...]

For each file: pyarrow (the Apache Arrow C++ reader) and DuckDB (its own Parquet reader) both
open it; the column names, types and nullability equal the table's schema file in `schemas/`
(the table named by the file's `emgpipe.table` metadata); both readers count the same rows;
the provenance metadata decodes (`emgpipe.version`, `emgpipe.stage`, `emgpipe.config` as JSON,
`emgpipe.inputs` as a JSON list of {path, sha256}). Exits 1 on the first mismatch, naming the
file. Run by tests/external/run.sh, which installs the readers from PyPI.
"""
import json
import pathlib
import sys

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq

REPO = pathlib.Path(__file__).resolve().parents[2]
ARROW_TYPES = {
    "utf8": (pa.string(), pa.large_string()),
    "float64": (pa.float64(),),
    "int64": (pa.int64(),),
    "int32": (pa.int32(),),
    "bool": (pa.bool_(),),
}
DUCKDB_TYPES = {
    "utf8": "VARCHAR",
    "float64": "DOUBLE",
    "int64": "BIGINT",
    "int32": "INTEGER",
    "bool": "BOOLEAN",
}


def fail(path, message):
    print(f"FAIL {path}: {message}")
    sys.exit(1)


def expand(fields, columns):
    """The schema file's fields with a repeated field (`repeated_per`, e.g. one column per
    channel, named by a template such as `{channel}_v`) replaced by the file's columns that
    match the template at its place."""
    out = []
    for field in fields:
        per = field.get("repeated_per")
        if per is None:
            out.append(field)
            continue
        prefix, suffix = field["name"].split("{" + per + "}")
        for column in columns[len(out):]:
            item = column[len(prefix):len(column) - len(suffix)] if suffix else column[len(prefix):]
            if not (column.startswith(prefix) and column.endswith(suffix) and item):
                break
            out.append({**field, "name": column})
    return out


def check(path, con, seen):
    meta = {k.decode(): v.decode() for k, v in (pq.read_metadata(path).metadata or {}).items()}
    table = meta.get("emgpipe.table")
    if table is None:
        fail(path, "no emgpipe.table metadata")
    schema = json.loads((REPO / "schemas" / f"{table}.json").read_text())
    arrow = pq.read_table(path)
    expected = expand(schema["fields"], arrow.schema.names)
    if [f.name for f in arrow.schema] != [f["name"] for f in expected]:
        fail(path, f"columns {arrow.schema.names} != schemas/{table}.json {[f['name'] for f in expected]}")
    for field, spec in zip(arrow.schema, expected):
        if field.type not in ARROW_TYPES[spec["type"]]:
            fail(path, f"{field.name}: pyarrow type {field.type}, schema says {spec['type']}")
        if field.nullable != spec["nullable"]:
            fail(path, f"{field.name}: nullable {field.nullable}, schema says {spec['nullable']}")
        if not spec["nullable"] and arrow.column(field.name).null_count:
            fail(path, f"{field.name}: nulls in a non-nullable column")
    # One file alone: without the hive partition columns DuckDB would add from the path.
    described = con.execute(
        "DESCRIBE SELECT * FROM read_parquet(?, hive_partitioning = false)", [str(path)]
    ).fetchall()
    duck = [(row[0], row[1]) for row in described]
    want = [(f["name"], DUCKDB_TYPES[f["type"]]) for f in expected]
    if duck != want:
        fail(path, f"DuckDB sees {duck}, schema says {want}")
    (rows,) = con.execute(
        "SELECT count(*) FROM read_parquet(?, hive_partitioning = false)", [str(path)]
    ).fetchone()
    if rows != arrow.num_rows:
        fail(path, f"DuckDB counts {rows} rows, pyarrow {arrow.num_rows}")
    for key in ("emgpipe.version", "emgpipe.stage", "emgpipe.config", "emgpipe.inputs"):
        if key not in meta:
            fail(path, f"no {key} metadata")
    json.loads(meta["emgpipe.config"])
    inputs = json.loads(meta["emgpipe.inputs"])
    if not isinstance(inputs, list) or any(
        not isinstance(i, dict) or len(i.get("sha256", "")) != 64 for i in inputs
    ):
        fail(path, f"emgpipe.inputs is not a list of {{path, sha256}}: {inputs!r:.200}")
    seen[table] = seen.get(table, 0) + 1


def check_partitions(root, con):
    """A partitioned table read whole, as a user would (`<table>/subject=<id>/trial=<id>.parquet`):
    DuckDB's hive partition column `subject` equals the `subject_id` column in every row."""
    checked = 0
    for folder in sorted(p for p in pathlib.Path(root).rglob("*") if p.is_dir()):
        # A partitioned table has Parquet files right under its subject= folders; the cohort's
        # subjects/subject=<id>/ folders are whole output roots instead (checked file by file).
        if not any(
            c.is_dir() and c.name.startswith("subject=") and any(c.glob("*.parquet"))
            for c in folder.iterdir()
        ):
            continue
        pattern = str(folder / "subject=*" / "*.parquet")
        (bad,) = con.execute(
            "SELECT count(*) FROM read_parquet(?, hive_partitioning = true, union_by_name = true) "
            "WHERE subject <> subject_id",
            [pattern],
        ).fetchone()
        if bad:
            fail(folder, f"{bad} rows whose subject_id differs from their subject= folder")
        checked += 1
    return checked


def main(roots):
    con = duckdb.connect()
    seen = {}
    files = [p for root in roots for p in sorted(pathlib.Path(root).rglob("*.parquet"))]
    if not files:
        print(f"FAIL: no Parquet files under {roots}")
        sys.exit(1)
    for path in files:
        check(path, con, seen)
    partitioned = sum(check_partitions(root, con) for root in roots)
    print(
        f"ok: {len(files)} Parquet files, {len(seen)} tables ({partitioned} partitioned folders "
        f"read whole), read alike by pyarrow "
        f"{pa.__version__} and DuckDB {duckdb.__version__}: "
        + ", ".join(f"{t} ×{n}" for t, n in sorted(seen.items()))
    )


if __name__ == "__main__":
    main(sys.argv[1:])
