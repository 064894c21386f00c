#!/usr/bin/env python3
"""Real clients read a freshly generated softgrain dataset, every table, without workarounds.

Usage: python3 tests/read_dataset.py results/demo

For every data table (and every aggregate table, when `agg/` exists) it reads the table with
pandas (`read_parquet(dir)`), Polars (`read_parquet(glob)` and `scan_parquet(glob)` with a
filter), pyarrow.dataset (with a `group_by`) and DuckDB (`read_parquet(glob)`), and checks that
they agree on row counts, that no column name repeats, that indices and counts are signed, that
categoricals are categoricals, and that `_schema.json` describes every column. Then physical
invariants on the data: 0 < porosity < 1, z >= 0, areas > 0, wall-force balance (law area:
left = right, bottom = top; law l0: right - left = net inflation force), finite values, one
replicas row per replica, rows per replica matching the replicas and steps tables.
Exits non-zero with a message on the first violation.
"""
import json
import math
import sys
from pathlib import Path

import duckdb
import pandas as pd
import polars as pl
import pyarrow as pa
import pyarrow.dataset as pads


def fail(msg):
    print(f"read_dataset: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def read_everywhere(name, path, glob, dictionary):
    """One table by every client; returns the pandas frame."""
    df = pd.read_parquet(path)
    n = len(df)
    check(len(set(df.columns)) == len(df.columns), f"{name}: repeated column names")
    pe = pl.read_parquet(glob)
    check(pe.height == n, f"{name}: polars eager {pe.height} rows, pandas {n}")
    lazy = pl.scan_parquet(glob)
    cols = lazy.collect_schema().names()
    key = "friction" if "friction" in cols else cols[0]
    first = pe[key][0] if pe.height else None
    got = lazy.filter(pl.col(key) == first).collect().height if pe.height else 0
    want = int((pe[key] == first).sum()) if pe.height else 0
    check(got == want, f"{name}: polars lazy filter {got} rows, eager {want}")
    ds = pads.dataset(str(path), format="parquet")
    t = ds.to_table()
    check(t.num_rows == n, f"{name}: pyarrow.dataset {t.num_rows} rows, pandas {n}")
    if n and "friction" in t.column_names:
        # each row group carries the dictionary of the values it holds: pyarrow's group_by
        # needs them unified (pandas, Polars and DuckDB unify on their own)
        g = t.unify_dictionaries().group_by("friction").aggregate([([], "count_all")])
        check(sum(g.column("count_all").to_pylist()) == n, f"{name}: pyarrow group_by counts")
    con = duckdb.connect()
    dn = con.execute(f"select count(*) from read_parquet('{glob}')").fetchone()[0]
    check(dn == n, f"{name}: duckdb {dn} rows, pandas {n}")
    dcols = [r[0] for r in con.execute(f"describe select * from read_parquet('{glob}')").fetchall()]
    check(dcols == list(df.columns), f"{name}: duckdb columns {dcols} differ from pandas")
    # types: signed indices and counts, categoricals, the dictionary covers every column
    for f in t.schema:
        check(not pa.types.is_unsigned_integer(f.type), f"{name}.{f.name}: unsigned {f.type}")
    described = {c["name"]: c for c in dictionary["columns"]}
    for c in df.columns:
        check(c in described, f"{name}.{c}: not in _schema.json")
        check(described[c]["unit"] != "" and described[c]["doc"] != "", f"{name}.{c}: no unit or meaning")
        if described[c]["values"] is not None:
            check(isinstance(df[c].dtype, pd.CategoricalDtype), f"{name}.{c}: {df[c].dtype}, not categorical")
    return df


def main(out):
    out = Path(out)
    data = out / "data"
    manifest = json.loads((out / "_manifest.json").read_text())
    schema = json.loads((out / "_schema.json").read_text())
    n_rep = manifest["n_replicas"]
    check(manifest["pending"] == 0 and manifest["damaged"] == 0, f"manifest: {manifest['pending']} pending, {manifest['damaged']} damaged")
    frames = {}
    tables = [k[len("data/"):] for k in schema["tables"] if k.startswith("data/")]
    check(set(tables) >= {"replicas", "steps", "membranes", "contacts", "channels", "snapshots"}, f"data tables {tables}")
    for t in tables:
        # every table of the schema opens everywhere, also one the sweep does not record (its
        # zero-row schema.parquet)
        d = data / t
        check((d / "schema.parquet").is_file(), f"{t}: no schema.parquet")
        frames[t] = read_everywhere(t, d, str(d / "*.parquet"), schema["tables"][f"data/{t}"])
    empty = [t for t, f in frames.items() if len(f) == 0]
    print(f"tables without rows (not recorded by this sweep), read by every client: {empty}")
    # "none" is null, never an empty string, in every text column of data/ and agg/
    def no_empty_text(name, df):
        for c in df.columns:
            col = df[c]
            if isinstance(col.dtype, pd.CategoricalDtype) or col.dtype == object:
                empty = col.astype(object).map(lambda v: isinstance(v, str) and v == "")
                check(not empty.any(), f"{name}.{c}: {int(empty.sum())} empty strings (null expected)")
    for t, f in frames.items():
        no_empty_text(t, f)
    agg = out / "agg"
    if agg.exists():
        for f in sorted(agg.glob("*.parquet")):
            no_empty_text(f"agg/{f.stem}", read_everywhere(f"agg/{f.stem}", f, str(f), schema["tables"][f"agg/{f.stem}"]))
        fits = pd.read_parquet(agg / "tail_fits.parquet")
        check(fits["verdict"].isna().any() and fits["verdict"].notna().any(), "tail_fits.verdict: null where no comparison, set elsewhere")
        check(fits.loc[fits["model"] == "exp", "p2_name"].isna().all(), "tail_fits.p2_name of exp: null")
    reps, steps, mems, cons = (frames[k] for k in ["replicas", "steps", "membranes", "contacts"])
    check(len(reps) == n_rep, f"replicas rows {len(reps)} != {n_rep}")
    check(reps["replica_id"].nunique() == n_rep, "replica ids not unique")
    check(str(steps["step"].dtype) == "int32", f"step dtype {steps['step'].dtype}")
    check(str(reps["finished_at"].dtype).startswith("datetime64[us, UTC]"), f"finished_at dtype {reps['finished_at'].dtype}")
    check(((cons["i"] - cons["j"]) < 0).all(), "i - j must be negative (i < j) and must not wrap")

    # join steps to replicas, counts per replica
    j = steps.merge(reps[["replica_id", "status", "n_records"]], on="replica_id", how="left", validate="many_to_one")
    check(j["status"].notna().all(), "steps rows without a replica")
    per = j.groupby("replica_id", observed=True).size()
    nrec = reps.set_index("replica_id")["n_records"]
    check((per.reindex(nrec.index).fillna(0).astype(int) == nrec.astype(int)).all(), "steps rows != n_records")
    mem_rows = mems.groupby(["replica_id", "step"], observed=True).size()
    nm = steps.set_index(["replica_id", "step"])["n_membranes"]
    check((mem_rows.reindex(nm.index).fillna(0) == nm).all(), "membranes rows != N per step")
    con_rows = cons.groupby(["replica_id", "step"], observed=True).size()
    nc = steps.set_index(["replica_id", "step"])["n_contacts"]
    check((con_rows.reindex(nc.index).fillna(0) == nc).all(), "contacts rows != n_contacts per step")

    # physical invariants
    # (the columns the schema declares nullable read as NaN where null)
    nullable = [c["name"] for c in schema["tables"]["data/steps"]["columns"] if c["nullable"]]
    num = steps.select_dtypes("number")
    check(all(math.isfinite(x) for x in num.drop(columns=nullable, errors="ignore").to_numpy().ravel()), "non-finite step values")
    check(((steps["porosity"] > 0) & (steps["porosity"] < 1)).all(), "porosity outside (0, 1)")
    check((steps["z"] >= 0).all(), "negative z")
    check((mems["area"] > 0).all(), "non-positive membrane area")
    check((cons["f"] >= 0).all(), "negative contact force")
    ok = steps[steps["stop"] == "converged"]
    n_pts = ok["n_membranes"].astype(float) * ok["n_points"].astype(float)
    slack = n_pts * ok["tol"] * ok["p_l0"].clip(lower=1e-3 * ok["eps_l0"]) * 1.01 + 1e-9
    dx = ok["f_wall_right"] - ok["f_wall_left"]
    dy = ok["f_wall_top"] - ok["f_wall_bottom"]
    area = ok["pressure_law"] == "area"
    check(((dx - ok["f_inflation_net_x"]).abs() <= slack).all(), "x wall balance (incl. net inflation force) violated")
    check(((dy - ok["f_inflation_net_y"]).abs() <= slack).all(), "y wall balance (incl. net inflation force) violated")
    check((ok.loc[area, "f_inflation_net_x"].abs() < 1e-6).all(), "law area must have zero net inflation force")

    # Polars joins and groups like pandas
    ps = pl.read_parquet(str(data / "steps" / "*.parquet"))
    pr = pl.read_parquet(str(data / "replicas" / "*.parquet"))
    pj = ps.join(pr.select(["replica_id", "status"]), on="replica_id", how="left")
    check(pj["status"].null_count() == 0, "polars join left steps without replica")
    check(ps.group_by("friction").agg(pl.col("z").max()).height >= 1, "polars group_by")

    print(f"read_dataset: OK: {n_rep} replicas, {len(steps)} steps, {len(mems)} membrane rows, {len(cons)} contacts, "
          f"{len(frames)} data tables by pandas {pd.__version__}, polars {pl.__version__}, pyarrow {pa.__version__}, duckdb {duckdb.__version__}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "results/demo")
