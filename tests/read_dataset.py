#!/usr/bin/env python3
"""Real clients read a freshly generated softgrain dataset.

Usage: python3 tests/read_dataset.py results/demo

Reads every table with pandas (pyarrow engine) and with Polars, joins steps to replicas,
and checks column types, units metadata, row counts and physical invariants:
0 < porosity < 1, z >= 0, areas > 0, wall-force balance (law area: left = right, bottom = top;
law l0: right - left = net inflation force), finite values, one replicas row per replica.
Exits non-zero with a message on the first violation.
"""
import json
import math
import sys
from pathlib import Path

import pandas as pd
import polars as pl
import pyarrow.parquet as pq


def fail(msg):
    print(f"read_dataset: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def main(out):
    out = Path(out)
    data = out / "data"
    manifest = json.loads((out / "_manifest.json").read_text())
    n_rep = manifest["n_replicas"]
    check(manifest["pending"] == 0, f"manifest has {manifest['pending']} pending replicas")

    # pandas reads the directory as one dataset (ignores dot/underscore files)
    reps = pd.read_parquet(data / "replicas")
    steps = pd.read_parquet(data / "steps")
    mems = pd.read_parquet(data / "membranes")
    cons = pd.read_parquet(data / "contacts")
    check(len(reps) == n_rep, f"replicas rows {len(reps)} != {n_rep}")
    check(reps["replica_id"].nunique() == n_rep, "replica ids not unique")

    # types: dictionary-encoded categoricals, floats, unsigned ints, UTC timestamps
    check(isinstance(steps["friction"].dtype, pd.CategoricalDtype), f"friction dtype {steps['friction'].dtype}")
    check(isinstance(steps["stop"].dtype, pd.CategoricalDtype), f"stop dtype {steps['stop'].dtype}")
    check(str(steps["p_l0"].dtype) == "float64", f"p_l0 dtype {steps['p_l0'].dtype}")
    check(str(steps["n_membranes"].dtype) == "uint32", f"n_membranes dtype {steps['n_membranes'].dtype}")
    check(str(reps["finished_at"].dtype).startswith("datetime64[us, UTC]"), f"finished_at dtype {reps['finished_at'].dtype}")

    # units metadata on fields, provenance in key-value metadata
    f0 = sorted((data / "steps").glob("part-*.parquet"))[0]
    sch = pq.read_schema(f0)
    unit = lambda c: (sch.field(c).metadata or {}).get(b"unit", b"").decode()
    check(unit("f_wall") == "F", f"f_wall unit '{unit('f_wall')}'")
    check(unit("box") == "r0", f"box unit '{unit('box')}'")
    prov = json.loads(pq.read_metadata(f0).metadata[b"softgrain.provenance"])
    check(prov["replica_id"] == f0.stem.removeprefix("part-"), "provenance replica id")
    check(prov["plan_hash"] == manifest["plan_hash"], "provenance plan hash")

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
    num = steps.select_dtypes("number")
    check(all(math.isfinite(x) for x in num.drop(columns=["energy", "compress"], errors="ignore").to_numpy().ravel()), "non-finite step values")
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

    # Polars reads the same files with the same counts and types
    ps = pl.read_parquet(str(data / "steps" / "*.parquet"))
    pr = pl.read_parquet(str(data / "replicas" / "*.parquet"))
    check(ps.height == len(steps) and pr.height == n_rep, "polars row counts differ from pandas")
    check(ps.schema["p_l0"] == pl.Float64, f"polars p_l0 {ps.schema['p_l0']}")
    check(ps.schema["friction"] in (pl.Categorical, pl.Enum) or str(ps.schema["friction"]).startswith("Categorical"), f"polars friction {ps.schema['friction']}")
    pj = ps.join(pr.select(["replica_id", "status"]), on="replica_id", how="left")
    check(pj["status"].null_count() == 0, "polars join left steps without replica")
    z = ps.group_by("friction").agg(pl.col("z").max())
    check(z.height >= 1, "polars group_by")

    print(f"read_dataset: OK: {n_rep} replicas, {len(steps)} steps, {len(mems)} membrane rows, {len(cons)} contacts; "
          f"pandas {pd.__version__}, polars {pl.__version__}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "results/demo")
