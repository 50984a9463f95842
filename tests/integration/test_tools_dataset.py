"""rigsync export --dataset / rigsync query: several runs appended to one campaign dataset read back through DuckDB
exactly as their per-run parquet exports."""
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from rigsync import dataset, export
from rigsync.sim import logsim

pytest.importorskip("duckdb", reason="duckdb not installed (tools/requirements.txt)")


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("dataset")
    root = str(d / "ds")
    runs = {}
    for k, (camp, ins) in enumerate([("north", 10.0), ("north", 0.0), ("south", 10.0)]):
        log = str(d / f"run{k}.lcm")
        logsim.simulate(log, "walk", duration_s=2.0, seed=k, ins_rate_hz=ins)
        export.export(log, str(d / f"per{k}"), ["parquet"])
        dataset.append(log, root, camp)
        runs[f"run{k}"] = (camp, str(d / f"per{k}" / "parquet"), log)
    return root, runs


def test_query_over_runs_returns_the_per_run_rows(campaign):
    root, runs = campaign
    for ch in ("IMU", "FIX", "TRUTH", "INS"):
        got = dataset.query(root, f'SELECT * FROM "{ch}" ORDER BY run, t_ns, seq')
        want = []
        for run, (camp, per, _) in sorted(runs.items()):
            f = os.path.join(per, ch + ".parquet")
            if os.path.exists(f):
                w = pd.read_parquet(f)
                w["campaign"], w["run"], w["channel"] = camp, run, ch
                want.append(w)
        want = pd.concat(want, ignore_index=True).sort_values(["run", "t_ns", "seq"], ignore_index=True)
        assert len(got) == len(want) > 0, ch
        assert set(got["run"]) == set(want["run"]), ch
        for col in want.columns:
            a, b = got[col].to_numpy(), want[col].to_numpy()
            if a.dtype.kind in "if":
                assert np.array_equal(a, b, equal_nan=True), (ch, col)
            else:
                assert [str(x) for x in a] == [str(x) for x in b], (ch, col)
    n = dataset.query(root, "SELECT campaign, count(DISTINCT run) AS runs FROM IMU GROUP BY campaign ORDER BY 1")
    assert n.values.tolist() == [["north", 2], ["south", 1]]


def test_dataset_refuses_a_second_run_of_one_name_and_a_changed_schema(campaign, tmp_path):
    root, runs = campaign
    before = dataset.query(root, "SELECT count(*) AS n FROM IMU")["n"][0]
    camp, _, log = runs["run0"]
    with pytest.raises(ValueError, match="already has run run0"):
        dataset.append(log, root, camp)
    # a channel whose schema differs (FIX written as another type) is refused, and the dataset is untouched
    import pyarrow as pa
    sp = dataset._schema_path(root, "IMU")
    with open(sp, "rb") as f:
        good = f.read()
    try:
        with open(sp, "wb") as f:
            f.write(pa.schema([("t_ns", pa.int64()), ("other", pa.float32())]).serialize().to_pybytes())
        with pytest.raises(ValueError, match="channel IMU .* another schema"):
            dataset.append(log, root, camp, run="again")
    finally:
        with open(sp, "wb") as f:
            f.write(good)
    assert not os.path.exists(os.path.join(root, f"campaign={camp}", "run=again"))
    assert dataset.query(root, "SELECT count(*) AS n FROM IMU")["n"][0] == before


def test_cli_export_dataset_and_query(campaign, tmp_path, capsys):
    from rigsync import cli
    root, runs = campaign
    assert cli.main(["query", root, "SELECT run, count(*) AS n FROM FIX GROUP BY run ORDER BY run", "-o",
                     str(tmp_path / "q.csv")]) == 0
    q = pd.read_csv(tmp_path / "q.csv")
    assert q["run"].tolist() == sorted(runs)
    capsys.readouterr()
    assert cli.main(["query", str(tmp_path / "none"), "SELECT 1"]) == 1
    assert "no such folder" in capsys.readouterr().err
    assert cli.main(["query", root, "SELECT nope FROM IMU"]) == 1
    err = capsys.readouterr().err
    assert "nope" in err and "Traceback" not in err
    # the export command appends through --dataset too, and refuses a run it has
    camp, _, log = runs["run1"]
    assert cli.main(["export", log, "--dataset", root, "--campaign", camp, "--quiet"]) == 1
    assert "already has run run1" in capsys.readouterr().err
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "query", "--help"], check=False, capture_output=True,
                       text=True)
    assert "SELECT campaign, run" in r.stdout and "(default: 50)" in r.stdout
