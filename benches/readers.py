#!/usr/bin/env python3
"""Read times of every table of softgrain datasets by pandas, Polars and DuckDB, against a
one-file copy of the same table (`cargo bench --bench store` runs it; prints a Markdown table).

Usage: python3 benches/readers.py DATASET [DATASET ...]

For each dataset and table: pandas `read_parquet(dir)`, Polars `read_parquet(glob)`, Polars
`scan_parquet(glob).filter(friction == "zero").collect()`, DuckDB `select * from
read_parquet(glob)` into Arrow; each the best of 5, and the same on a one-file copy written by
pyarrow with default settings.
"""
import sys
import tempfile
import time
from pathlib import Path

import duckdb
import pandas as pd
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq


def best(f, n=5):
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        t.append(time.perf_counter() - t0)
    return min(t)


def readers(path, glob):
    con = duckdb.connect()
    return {
        "pandas": lambda: pd.read_parquet(path),
        "polars": lambda: pl.read_parquet(glob),
        "polars lazy+filter": lambda: pl.scan_parquet(glob).filter(pl.col("friction") == "zero").collect(),
        "duckdb": lambda: con.sql(f"select * from read_parquet('{glob}')").to_arrow_table(),
    }


def main(dirs):
    print("| dataset | table | files | rows | pandas | polars | polars lazy+filter | duckdb | worst ratio to one file |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for d in map(Path, dirs):
            for t in ["replicas", "steps", "membranes", "contacts"]:
                td = d / "data" / t
                files = sorted(p for p in td.glob("*.parquet"))
                if not files:
                    continue
                table = pa.concat_tables([pq.read_table(f) for f in files])
                one = Path(tmp) / f"{d.name}-{t}.parquet"
                pq.write_table(table, one)
                got = {k: best(f) for k, f in readers(td, str(td / "*.parquet")).items()}
                ref = {k: best(f) for k, f in readers(one, str(one)).items()}
                ratio = max(got[k] / ref[k] for k in got)
                cells = " | ".join(f"{got[k] * 1e3:.1f} ms ({ref[k] * 1e3:.1f})" for k in got)
                print(f"| {d.name} | {t} | {len(files)} | {table.num_rows} | {cells} | {ratio:.2f}x |")
    print()
    print("Each cell: best of 5 on the dataset (on a one-file copy). "
          f"pandas {pd.__version__}, polars {pl.__version__}, duckdb {duckdb.__version__}, pyarrow {pa.__version__}.")


if __name__ == "__main__":
    main(sys.argv[1:])
