"""`rigsync query DIR SQL`: SQL (DuckDB) over a campaign dataset written by `rigsync export --dataset DIR`."""
from __future__ import annotations

import argparse
import sys

from ..cli import RawEpilogHelpFormatter

EXAMPLES = """\
Every channel of the dataset is a view of that name over all its runs, with the columns campaign, run and
channel from the folder names. Examples:

  rigsync query DATA "SELECT campaign, run, count(*) AS n FROM IMU GROUP BY ALL ORDER BY run"
  rigsync query DATA "SELECT run, max(since_fix_s) FROM POSE GROUP BY run"
  rigsync query DATA "SELECT run, avg(reproj_rms_px) AS px FROM FIX WHERE campaign = 'north' GROUP BY run"
  rigsync query DATA "SELECT p.run, p.t_ns, p.p_x_m - t.p_x_m AS ex FROM POSE p JOIN TRUTH t USING (run, t_ns)"
  rigsync query DATA --tables            # the channels and their columns
  rigsync query DATA "..." -o out.csv    # or out.parquet

Outside rigsync the same files read as one hive-partitioned table:
  duckdb: SELECT * FROM read_parquet('DATA/campaign=*/run=*/channel=IMU/*.parquet', hive_partitioning=true)
  dask:   dask.dataframe.read_parquet('DATA/campaign=*/run=*/channel=IMU/')   spark: spark.read.parquet('DATA')
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("query", help="SQL (DuckDB) over a campaign dataset (rigsync export --dataset)",
                       description="Runs SQL over a campaign dataset with DuckDB.", epilog=EXAMPLES,
                       formatter_class=RawEpilogHelpFormatter)
    p.add_argument("dataset", help="the dataset folder (rigsync export LOG --dataset DIR)")
    p.add_argument("sql", nargs="?", help="the SQL statement")
    p.add_argument("-o", "--out", help="write the result to this .csv or .parquet file (default: none, print it)")
    p.add_argument("--tables", action="store_true", help="list the channels' views and their columns")
    p.add_argument("--max-rows", type=int, default=50, help="rows printed at most")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import pandas as pd

    from .. import dataset
    if args.tables:
        con = dataset.connect(args.dataset)
        for ch in dataset.channels(args.dataset):
            cols = con.execute(f'DESCRIBE "{ch}"').df()
            print(f"{ch}: " + ", ".join(f"{c} {t}" for c, t in zip(cols["column_name"], cols["column_type"])))
        return 0
    if not args.sql:
        raise ValueError("give the SQL (or --tables); see rigsync query --help for examples")
    try:
        df = dataset.query(args.dataset, args.sql)
    except Exception as e:           # duckdb's errors: the SQL's fault, said in one line
        if type(e).__module__.startswith("duckdb") or "duckdb" in type(e).__module__:
            raise ValueError(f"{type(e).__name__}: {e}") from None
        raise
    if args.out:
        if args.out.endswith(".parquet"):
            df.to_parquet(args.out, index=False)
        else:
            df.to_csv(args.out, index=False)
        print(f"{len(df)} rows -> {args.out}")
        return 0
    with pd.option_context("display.max_rows", args.max_rows, "display.width", 200):
        print(df.to_string(max_rows=args.max_rows))
    print(f"({len(df)} rows)", file=sys.stderr)
    return 0
