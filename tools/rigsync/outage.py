"""The outage study: how fast the fused position drifts when the camera fixes stop, replayed offline on Dask.

For each log: one full-aiding replay (rigsync-estimator --replay), then one replay per case, each on a filtered
copy of the log (written with rigsync.logwrite): the FIX events whose frame instant falls in a window
[start, start + gap) removed (every --gaps length at --starts start times along the log), or the fixes decimated
to a fraction (--fix-rate). Each case's POSE is compared with the reference: the log's TRUTH channel (pose_t or
truth_t) when it has one, else the full-aiding replay. Per case: the horizontal error at the end of the gap and
along it, the time until it first exceeds the AR tolerance, the time to reconverge after the gap (back within
the tolerance and staying there for RECONVERGED_HOLD_S), and whether `reliable` dropped in time (a drop after
the tolerance was exceeded, or none, is a miss). The replays run as Dask tasks (dask.distributed).
"""
from __future__ import annotations

import functools
import logging
import os
import shutil
import subprocess
import tempfile
import time

import numpy as np

RECONVERGED_HOLD_S = 1.0
TAU_STEP_S = 0.25          # the error-growth curve is sampled this often into each gap


# ------------------------------------------------------------------ log reading and filtering (in the tasks)

@functools.lru_cache(maxsize=8)
def _events(log: str) -> tuple:
    """(utime_us, channel, data) of every event of the log (cached per worker process)."""
    import lcm
    return tuple((ev.timestamp, ev.channel, ev.data) for ev in lcm.EventLog(log, "r"))


def _fix_t_ns(data: bytes) -> int:
    import rigsync
    return int(rigsync.camera_fix_t.decode(data).header.t_ns)


def write_filtered(log: str, out: str, fix_channel: str, windows=(), keep_rate: float | None = None) -> tuple[int, int]:
    """A copy of log at out without the fixes in windows [(a_ns, b_ns), ...], or keeping the fraction keep_rate
    of them (evenly: fix k is kept when floor(k * rate) steps); returns (fixes kept, fixes removed)."""
    from . import logwrite
    evs = []
    kept = removed = k = 0
    for ts, ch, data in _events(log):
        if ch == fix_channel:
            drop = False
            if windows:
                t = _fix_t_ns(data)
                drop = any(a <= t < b for a, b in windows)
            if keep_rate is not None:
                drop = drop or np.floor((k + 1) * keep_rate) == np.floor(k * keep_rate)
            k += 1
            if drop:
                removed += 1
                continue
            kept += 1
        evs.append((ts * 1000, ch, data))
    logwrite.write_events(out, evs, epoch_us=0, sort=False)
    return kept, removed


def read_pose(log: str, channel: str) -> dict:
    from . import logread
    tables, _, _ = logread.read_log(log, channels=[channel])
    if channel not in tables:
        raise ValueError(f"{log}: no {channel} channel")
    c = tables[channel]
    o = np.argsort(c["t_ns"], kind="stable")
    out = {"t_ns": np.asarray(c["t_ns"], np.int64)[o],
           "p": np.stack([c["p_x_m"], c["p_y_m"], c["p_z_m"]], 1)[o]}
    for k in ("reliable", "since_fix_s", "horiz_err_2sigma_m"):
        if k in c:
            out[k] = np.asarray(c[k])[o]
    if "cov_p_m2_00" in c:
        out["cov_h"] = np.stack([c["cov_p_m2_00"], c["cov_p_m2_01"], c["cov_p_m2_11"]], 1)[o]
    return out


def nees_h(est: dict, ref: dict, t_ns: int) -> float:
    """The horizontal NEES (2 dof: 2 on average when the covariance is right) of est at the record nearest t_ns."""
    if "cov_h" not in est or not len(est["t_ns"]):
        return np.nan
    k = int(np.clip(np.searchsorted(est["t_ns"], t_ns), 0, len(est["t_ns"]) - 1))
    rt = ref["t_ns"].astype(np.float64)
    d = np.array([est["p"][k, i] - np.interp(float(est["t_ns"][k]), rt, ref["p"][:, i]) for i in range(2)])
    a, b, c = est["cov_h"][k]
    P = np.array([[a, b], [b, c]])
    try:
        return float(d @ np.linalg.solve(P, d))
    except np.linalg.LinAlgError:
        return np.nan


def replay(est: str, rig: str, config: str | None, log: str, out: str, pose_channel: str = "POSE") -> dict:
    cmd = [est, "--rig", rig, "--replay", log, "--out", out, "--quiet", "--pose-channel", pose_channel]
    if config:
        cmd[1:1] = ["--config", config]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"rigsync-estimator --replay {log} failed ({r.returncode}): {r.stderr.strip()[-400:]}")
    return read_pose(out, pose_channel)


# ------------------------------------------------------------------ metrics

def horizontal_error(est: dict, ref: dict) -> np.ndarray:
    """|est - ref| in the horizontal plane at est's instants (ref interpolated; NaN outside ref's span)."""
    t = est["t_ns"].astype(np.float64)
    rt = ref["t_ns"].astype(np.float64)
    e = np.full(len(t), np.nan)
    inside = (t >= rt[0]) & (t <= rt[-1])
    d = np.stack([est["p"][inside, i] - np.interp(t[inside], rt, ref["p"][:, i]) for i in range(2)], 1)
    e[inside] = np.hypot(d[:, 0], d[:, 1])
    return e


def window_metrics(est: dict, ref: dict, a_ns: int, b_ns: int, tol: float, t_end_ns: int) -> dict:
    e = horizontal_error(est, ref)
    t = est["t_ns"]
    g = (b_ns - a_ns) / 1e9
    taus = np.arange(0.0, g + 1e-9, TAU_STEP_S)
    at = a_ns + np.round(taus * 1e9).astype(np.int64)
    ok = np.isfinite(e)
    growth = np.interp(at.astype(float), t[ok].astype(float), e[ok]) if ok.any() else np.full(len(taus), np.nan)
    err_end = float(growth[-1])
    after = (t >= a_ns) & ok
    over = after & (e > tol)
    t_exceed = float((t[over][0] - a_ns) / 1e9) if over.any() else np.nan
    rel = est.get("reliable")
    t_drop = np.nan
    if rel is not None:
        dropped = (t >= a_ns) & ~rel.astype(bool)
        t_drop = float((t[dropped][0] - a_ns) / 1e9) if dropped.any() else np.nan
    miss = bool(np.isfinite(t_exceed) and not (np.isfinite(t_drop) and t_drop <= t_exceed))
    # reconverged: the first instant after the gap from which the error stays within tol for RECONVERGED_HOLD_S
    # (0 when it never exceeded tol; NaN when the log ends first)
    t_reconv = 0.0
    if np.isfinite(t_exceed):
        t_reconv = np.nan
        post = (t >= b_ns) & ok
        tp, ep = t[post], e[post]
        if len(tp):
            hold = int(RECONVERGED_HOLD_S * 1e9)
            bad = ep > tol
            idx = np.where(bad, np.arange(len(tp)), len(tp))
            next_bad = np.minimum.accumulate(idx[::-1])[::-1]          # first index >= j above tol
            t_next_bad = np.append(tp, np.iinfo(np.int64).max)[next_bad]
            good = ~bad & (t_next_bad >= tp + hold) & (tp + hold <= tp[-1])
            if good.any():
                t_reconv = float((tp[np.argmax(good)] - b_ns) / 1e9)
    return {"err_end_m": err_end, "nees_end": nees_h(est, ref, b_ns),
            "err_max_m": float(np.nanmax(growth)) if len(growth) else np.nan,
            "t_exceed_s": t_exceed, "t_reliable_drop_s": t_drop, "reliable_miss": miss,
            "t_reconverge_s": t_reconv, "growth": growth.tolist()}


def rate_metrics(est: dict, ref: dict, tol: float, t_from_ns: int) -> dict:
    e = horizontal_error(est, ref)
    m = np.isfinite(e) & (est["t_ns"] >= t_from_ns)
    em = e[m]
    rel = est.get("reliable")
    miss = float(np.mean((em > tol) & rel[m].astype(bool))) if rel is not None and len(em) else np.nan
    return {"err_rms_m": float(np.sqrt(np.mean(em ** 2))) if len(em) else np.nan,
            "err_p95_m": float(np.percentile(em, 95)) if len(em) else np.nan,
            "err_max_m": float(em.max()) if len(em) else np.nan,
            "frac_over_tol": float(np.mean(em > tol)) if len(em) else np.nan, "frac_reliable_miss": miss}


# ------------------------------------------------------------------ the Dask tasks

def task_baseline(log: str, est: str, rig: str, config: str | None, tmp: str, fix_channel: str) -> dict:
    out = os.path.join(tmp, f"base-{abs(hash(log)) % 10**10}.lcm")
    p = replay(est, rig, config, log, out)
    os.unlink(out)
    return p


def task_case(case: dict, ref: dict, est: str, rig: str, config: str | None, tmp: str, fix_channel: str,
              tol: float) -> dict:
    d = tempfile.mkdtemp(dir=tmp)
    try:
        src = os.path.join(d, "in.lcm")
        windows = [(case["a_ns"], case["b_ns"])] if case["kind"] == "gap" else ()
        kept, removed = write_filtered(case["log"], src, fix_channel, windows,
                                       case["rate"] if case["kind"] == "rate" else None)
        p = replay(est, rig, config, src, os.path.join(d, "out.lcm"))
    finally:
        shutil.rmtree(d, ignore_errors=True)
    r = dict(case)
    r["fixes_removed"], r["fixes_kept"] = removed, kept
    if case["kind"] == "gap":
        r.update(window_metrics(p, ref, case["a_ns"], case["b_ns"], tol, case["t_end_ns"]))
    else:
        r.update(rate_metrics(p, ref, tol, case["t_from_ns"]))
    return r


# ------------------------------------------------------------------ the study

def channel_types(log: str) -> dict[str, str]:
    from .overlay import _channels_of
    return _channels_of(log)


def plan(log: str, gaps: list[float], starts: int, rates: list[float], warmup_s: float, tail_s: float,
         fix_channel: str, imu_channel: str = "IMU") -> list[dict]:
    """The cases of one log (needs IMU and FIX)."""
    from . import logread, outfiles
    outfiles.check_log(log)
    types = channel_types(log)
    missing = [f"{c} ({t})" for c, t in ((imu_channel, "imu_t"), (fix_channel, "camera_fix_t"))
               if types.get(c) != t]
    if missing:
        raise ValueError(f"{log}: the outage study needs {' and '.join(missing)}; the log has "
                         f"{', '.join(f'{c} ({t})' for c, t in sorted(types.items())) or 'nothing'}")
    tables, _, _ = logread.read_log(log, channels=[fix_channel, imu_channel])
    ft = np.sort(tables[fix_channel]["t_ns"])
    t0, t1 = int(tables[imu_channel]["t_ns"].min()), int(tables[imu_channel]["t_ns"].max())
    cases = []
    for g in gaps:
        lo, hi = max(t0 + warmup_s * 1e9, ft[0]), t1 - (g + tail_s) * 1e9
        if hi < lo:
            continue
        for s in np.unique(np.linspace(lo, hi, starts).round().astype(np.int64)):
            cases.append({"log": log, "kind": "gap", "gap_s": float(g), "start_s": float((s - t0) / 1e9),
                          "a_ns": int(s), "b_ns": int(s + round(g * 1e9)), "t_end_ns": t1, "rate": np.nan})
    for r in rates:
        cases.append({"log": log, "kind": "rate", "gap_s": np.nan, "start_s": np.nan, "a_ns": 0, "b_ns": 0,
                      "t_end_ns": t1, "rate": float(r), "t_from_ns": int(t0 + warmup_s * 1e9)})
    if not cases:
        raise ValueError(f"{log}: {(t1 - t0) / 1e9:.1f} s of IMU is too short for gaps {gaps} after a "
                         f"{warmup_s} s warm-up and a {tail_s} s tail")
    return cases


def reference_of(log: str, types: dict, reference: str | None) -> tuple[str, dict | None]:
    """('TRUTH', poses) when the log has a truth channel (or the named one), else ('full-aiding', None)."""
    ch = reference or ("TRUTH" if types.get("TRUTH") in ("pose_t", "truth_t") else None)
    if ch is None:
        return "full-aiding", None
    if types.get(ch) not in ("pose_t", "truth_t"):
        raise ValueError(f"{log}: reference channel {ch} is not a pose_t/truth_t channel")
    return ch, read_pose(log, ch)


def study(logs: list[str], rig: str, out: str, gaps=(1, 2, 5, 10, 20), starts: int = 10, rates=(),
          config: str | None = None, tol: float = 0.25, warmup_s: float = 10.0, tail_s: float = 5.0,
          workers: int | None = None, scheduler: str | None = None, fix_channel: str = "FIX",
          reference: str | None = None, progress: bool = True, plots: bool = True) -> dict:
    """Runs the study; writes out/cases.csv, cases.parquet, curve.csv, growth.png, summary.json; returns the
    summary (with the case table as a DataFrame under 'cases')."""
    import json

    import pandas as pd
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    from . import paths
    est = paths.service("rigsync-estimator")
    if not os.path.exists(rig):
        raise ValueError(f"rig file {rig}: no such file")
    all_cases, refs = [], {}
    for log in logs:
        types = channel_types(log) if os.path.exists(log) else {}
        cases = plan(log, list(gaps), starts, list(rates), warmup_s, tail_s, fix_channel)
        refs[log] = reference_of(log, types, reference)
        all_cases += cases
    for i, c in enumerate(all_cases):
        c["case"] = i
    os.makedirs(out, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="rigsync-outage-")
    cluster = None
    t_start = time.perf_counter()
    try:
        if scheduler:
            client = Client(scheduler)
        else:
            n = workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.CRITICAL)
            client = Client(cluster)
        n_workers = len(client.scheduler_info().get("workers", {}))
        base = {log: client.submit(task_baseline, log, est, rig, config, tmp, fix_channel, pure=False)
                for log in logs}
        ref_f = {}
        for log in logs:
            kind, poses = refs[log]
            # a list of one: a dict scattered alone is scattered per key ("t_ns", "p": the same keys for every log)
            ref_f[log] = client.scatter([poses], hash=False)[0] if poses is not None else base[log]
        futs = [client.submit(task_case, c, ref_f[c["log"]], est, rig, config, tmp, fix_channel, tol, pure=False)
                for c in all_cases]
        rows = []
        with tqdm(total=len(futs), desc="outage replays", unit="replay", disable=not progress) as bar:
            for f in as_completed(futs):
                rows.append(f.result())
                bar.update(1)
        base_res = {log: base[log].result() for log in logs}
        client.close()
    finally:
        if cluster is not None:
            cluster.close()
        shutil.rmtree(tmp, ignore_errors=True)
    wall = time.perf_counter() - t_start
    rows.sort(key=lambda r: r["case"])
    df = pd.DataFrame(rows)
    df["reference"] = [refs[log][0] for log in df["log"]]
    df = df.drop(columns=[c for c in ("t_from_ns",) if c in df.columns])
    table = df.drop(columns=["growth"]) if "growth" in df.columns else df
    table.to_csv(os.path.join(out, "cases.csv"), index=False)
    table.to_parquet(os.path.join(out, "cases.parquet"), index=False)
    curve = summarise(df)
    curve.to_csv(os.path.join(out, "curve.csv"), index=False)
    # the reference's own error: full-aiding replay against it (the floor of every curve)
    floor = {}
    for log in logs:
        kind, poses = refs[log]
        if poses is not None:
            e = horizontal_error(base_res[log], poses)
            floor[log] = float(np.nanmedian(e))
    summary = {"logs": list(logs), "cases": len(df), "workers": n_workers, "wall_s": wall, "tolerance_m": tol,
               "reference": {log: refs[log][0] for log in logs}, "full_aiding_median_err_m": floor,
               "curve": curve.to_dict(orient="records")}
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2, default=float)
    if plots:
        plot(df, curve, tol, out)
    summary["table"] = df
    return summary


def summarise(df: "pandas.DataFrame") -> "pandas.DataFrame":  # noqa: F821
    """Per gap length: cases, median and 95 % band (2.5, 97.5 percentiles) of the error at the gap's end, median
    time to exceed the tolerance and to reconverge, reliable misses; per fix rate: the medians of its metrics."""
    import pandas as pd
    out = []
    g = df[df["kind"] == "gap"]
    for gap, d in g.groupby("gap_s"):
        e = d["err_end_m"].to_numpy(float)
        out.append({"kind": "gap", "gap_s": gap, "rate": np.nan, "cases": len(d), "err_end_median_m": np.median(e),
                    "err_end_p2_5_m": np.percentile(e, 2.5), "err_end_p97_5_m": np.percentile(e, 97.5),
                    "exceeded": int(np.isfinite(d["t_exceed_s"]).sum()),
                    "t_exceed_median_s": float(np.nanmedian(d["t_exceed_s"])) if np.isfinite(d["t_exceed_s"]).any()
                    else np.nan,
                    "t_reconverge_median_s": float(np.nanmedian(d["t_reconverge_s"]))
                    if np.isfinite(d["t_reconverge_s"]).any() else np.nan,
                    "reliable_misses": int(d["reliable_miss"].sum())})
    if "rate" in df:
        for rate, d in df[df["kind"] == "rate"].groupby("rate"):
            out.append({"kind": "rate", "gap_s": np.nan, "rate": rate, "cases": len(d),
                        "err_end_median_m": float(np.median(d["err_rms_m"])),
                        "err_end_p2_5_m": np.nan, "err_end_p97_5_m": float(np.median(d["err_p95_m"])),
                        "exceeded": int((d["frac_over_tol"] > 0).sum()), "t_exceed_median_s": np.nan,
                        "t_reconverge_median_s": np.nan,
                        "reliable_misses": int((d["frac_reliable_miss"] > 0).sum())})
    return pd.DataFrame(out)


def plot(df: "pandas.DataFrame", curve: "pandas.DataFrame", tol: float, out: str) -> None:  # noqa: F821
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    c = curve[curve["kind"] == "gap"]
    if not len(c):
        return
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    ax[0].fill_between(c["gap_s"], c["err_end_p2_5_m"], c["err_end_p97_5_m"], alpha=0.3, label="95 % band")
    ax[0].plot(c["gap_s"], c["err_end_median_m"], "o-", label="median")
    ax[0].errorbar(c["gap_s"], c["err_end_median_m"], fmt="none", capsize=4, ecolor="C0",
                   yerr=[c["err_end_median_m"] - c["err_end_p2_5_m"], c["err_end_p97_5_m"] - c["err_end_median_m"]])
    ax[0].axhline(tol, color="r", ls="--", label=f"AR tolerance {tol} m")
    ax[0].set(xlabel="outage length, s", ylabel="horizontal error at the end of the outage, m",
              title="error against outage length")
    ax[0].legend()
    g = df[df["kind"] == "gap"]
    for gap, d in g.groupby("gap_s"):
        m = np.array([np.asarray(x, float) for x in d["growth"]])
        tau = np.arange(m.shape[1]) * TAU_STEP_S
        ax[1].plot(tau, np.median(m, 0), label=f"{gap:g} s")
        ax[1].fill_between(tau, np.percentile(m, 2.5, 0), np.percentile(m, 97.5, 0), alpha=0.15)
    ax[1].axhline(tol, color="r", ls="--")
    ax[1].set(xlabel="time into the outage, s", ylabel="horizontal error, m", title="error growth (median, 95 %)")
    ax[1].legend(title="outage")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "growth.png"), dpi=100)
    plt.close(fig)
