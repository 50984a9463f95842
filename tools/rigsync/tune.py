"""Filter tuning: the estimator's noise parameters chosen by a real optimiser (scipy) on outage replays.

The parameters (log-scale factors on the starting tuning's values, the Allan figures when the start comes from
`rigsync allan`): process noise per state block (imu.arw_deg_sqrt_h: attitude, imu.vrw_m_s_sqrt_h: velocity,
imu.pos_rw_m_sqrt_s: position, imu.gyro_bias_instability_deg_h and imu.accel_bias_instability_mg: the biases),
the fix noise (camera.pos_sigma_scale, the factor on each fix's own sigma, and camera.pos_sigma_floor_m, its floor)
and the gate (camera.gate_chi2). The objective over the outage cases of a set (each a replay
with the fixes removed in one window, against the log's reference):

    J = mean(err_end / tolerance) + NEES_WEIGHT * |ln(mean(NEES_end) / 2)| + MISS_WEIGHT * (reliable misses / cases)

(the error at the gap's end, the mean of its horizontal NEES against 2, the mean of a chi-square with 2 degrees of
freedom: a per-case log ratio would aim each NEES at 2, above the distribution's median 1.39, and tune the filter
over-confident; and late `reliable` drops). The windows of each log
are split by start time: those in the first half tune, those in the second half are held apart and only scored,
before and after (never scored on what it tuned on). The replays run on Dask like the outage study's.
"""
from __future__ import annotations

import copy
import logging
import os
import shutil
import tempfile

import numpy as np

PARAMS = (("imu", "arw_deg_sqrt_h"), ("imu", "vrw_m_s_sqrt_h"), ("imu", "pos_rw_m_sqrt_s"),
          ("imu", "gyro_bias_instability_deg_h"), ("imu", "accel_bias_instability_mg"),
          ("camera", "pos_sigma_scale"), ("camera", "pos_sigma_floor_m"), ("camera", "gate_chi2"))
DEFAULTS = {("imu", "arw_deg_sqrt_h"): 0.8, ("imu", "vrw_m_s_sqrt_h"): 0.1, ("imu", "pos_rw_m_sqrt_s"): 0.001,
            ("imu", "gyro_bias_instability_deg_h"): 20.0, ("imu", "accel_bias_instability_mg"): 0.1,
            ("camera", "pos_sigma_scale"): 1.0, ("camera", "pos_sigma_floor_m"): 0.003,
            ("camera", "gate_chi2"): 16.27}
BOUND = np.log(10.0)           # each factor within 1/10 .. 10 of its start
NEES_WEIGHT = 0.5
MISS_WEIGHT = 2.0


def start_values(base: dict) -> np.ndarray:
    return np.array([float((base.get(s) or {}).get(k, DEFAULTS[(s, k)])) for s, k in PARAMS])


def config_with(base: dict, values: np.ndarray) -> dict:
    c = copy.deepcopy(base)
    for (s, k), v in zip(PARAMS, values):
        c.setdefault(s, {})
        c[s][k] = float(v)
    return c


def objective(rows: list[dict], tol: float) -> float:
    e = np.array([r["err_end_m"] for r in rows], float)
    n = np.array([r["nees_end"] for r in rows], float)
    m = np.array([r["reliable_miss"] for r in rows], bool)
    n = n[np.isfinite(n) & (n > 0)]
    nees = float(abs(np.log(np.mean(n) / 2.0))) if len(n) else 10.0
    return float(np.nanmean(e / tol) + NEES_WEIGHT * nees + MISS_WEIGHT * m.mean())


def task_prepare(case: dict, tmp: str, fix_channel: str) -> str:
    from . import outage
    path = os.path.join(tmp, f"case{case['case']}.lcm")
    outage.write_filtered(case["log"], path, fix_channel, [(case["a_ns"], case["b_ns"])])
    return path


def task_eval(case: dict, src: str, ref: dict, est: str, rig: str, config: str, tol: float) -> dict:
    from . import outage
    d = tempfile.mkdtemp(dir=os.path.dirname(src))
    try:
        p = outage.replay(est, rig, config, src, os.path.join(d, "out.lcm"))
    finally:
        shutil.rmtree(d, ignore_errors=True)
    r = outage.window_metrics(p, ref, case["a_ns"], case["b_ns"], tol, case["t_end_ns"])
    r.pop("growth")
    r["case"] = case["case"]
    return r


def tune(logs: list[str], rig: str, out: str, base_config: str | None = None, gaps=(2.0, 5.0, 10.0), starts: int = 6,
         tol: float = 0.25, warmup_s: float = 10.0, tail_s: float = 3.0, max_evals: int = 40,
         workers: int | None = None, scheduler: str | None = None, fix_channel: str = "FIX",
         reference: str | None = None, progress: bool = True) -> dict:
    """Writes out/tuning.yaml and out/report.json, out/report.md; returns the report."""
    import json

    import yaml
    from dask.distributed import Client, LocalCluster
    from scipy.optimize import minimize
    from tqdm import tqdm

    from . import outage, paths
    est = paths.service("rigsync-estimator")
    base = {}
    if base_config:
        with open(base_config) as f:
            base = yaml.safe_load(f) or {}
    x0 = start_values(base)
    cases, refs = [], {}
    for log in logs:
        cs = [c for c in outage.plan(log, list(gaps), starts, [], warmup_s, tail_s, fix_channel) if c["kind"] == "gap"]
        kind, poses = outage.reference_of(log, outage.channel_types(log), reference)
        if poses is None:
            raise ValueError(f"{log}: tuning needs a reference (a TRUTH channel, or --reference CHANNEL)")
        refs[log] = poses
        mid = np.median([c["a_ns"] for c in cs])
        for c in cs:
            c["set"] = "tune" if c["a_ns"] < mid else "held"
        cases += cs
    for i, c in enumerate(cases):
        c["case"] = i
    tune_cases = [c for c in cases if c["set"] == "tune"]
    held_cases = [c for c in cases if c["set"] == "held"]
    if not tune_cases or not held_cases:
        raise ValueError("too few outage windows to hold some apart: give longer logs or more --starts")
    os.makedirs(out, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="rigsync-tune-")
    cluster = None
    history = []
    try:
        if scheduler:
            client = Client(scheduler)
        else:
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL)
            client = Client(cluster)
        src = dict(zip([c["case"] for c in cases],
                       client.gather([client.submit(task_prepare, c, tmp, fix_channel, pure=False) for c in cases])))
        ref_f = {log: client.scatter([p], hash=False)[0] for log, p in refs.items()}   # a list: see outage.study
        k_eval = [0]

        def run_set(values, cs):
            k_eval[0] += 1
            cfg = os.path.join(tmp, f"tuning{k_eval[0]}.yaml")
            with open(cfg, "w") as f:
                yaml.safe_dump(config_with(base, values), f, sort_keys=False)
            fs = [client.submit(task_eval, c, src[c["case"]], ref_f[c["log"]], est, rig, cfg, tol, pure=False)
                  for c in cs]
            return sorted(client.gather(fs), key=lambda r: r["case"])

        bar = tqdm(total=max_evals, desc="tune", unit="eval", disable=not progress)

        def f(z):
            vals = x0 * np.exp(np.clip(z, -BOUND, BOUND))
            j = objective(run_set(vals, tune_cases), tol)
            history.append({"factors": np.exp(np.clip(z, -BOUND, BOUND)).tolist(), "J_tune": j})
            bar.update(1)
            bar.set_postfix(J=f"{j:.3f}")
            return j

        res = minimize(f, np.zeros(len(PARAMS)), method="Nelder-Mead",
                       options={"maxfev": max_evals, "xatol": 0.05, "fatol": 1e-3, "initial_simplex":
                                np.vstack([np.zeros(len(PARAMS)), np.eye(len(PARAMS)) * 0.7])})
        bar.close()
        best = x0 * np.exp(np.clip(res.x, -BOUND, BOUND))
        before_tune, after_tune = history[0]["J_tune"], float(res.fun)
        before_rows, after_rows = run_set(x0, held_cases), run_set(best, held_cases)
        client.close()
    finally:
        if cluster is not None:
            cluster.close()
        shutil.rmtree(tmp, ignore_errors=True)

    def stats(rows):
        e = np.array([r["err_end_m"] for r in rows])
        n = np.array([r["nees_end"] for r in rows])
        return {"J": objective(rows, tol), "err_end_median_m": float(np.median(e)),
                "nees_end_median": float(np.nanmedian(n)), "nees_end_mean": float(np.nanmean(n)),
                "reliable_misses": int(sum(r["reliable_miss"] for r in rows)),
                "cases": len(rows)}
    report = {"logs": list(logs), "objective": "mean(err_end/tol) + 0.5 |ln(mean(NEES_end)/2)| + 2 miss_rate",
              "tolerance_m": tol, "gaps_s": list(gaps), "evaluations": len(history),
              "optimiser": f"scipy.optimize.minimize Nelder-Mead ({res.message})",
              "tuned_on": {"cases": len(tune_cases), "J_before": before_tune, "J_after": after_tune},
              "held_apart": {"before": stats(before_rows), "after": stats(after_rows)},
              "parameters": {f"{s}.{k}": {"before": float(a), "after": float(b)} for (s, k), a, b in
                             zip(PARAMS, x0, best)}}
    with open(os.path.join(out, "tuning.yaml"), "w") as f:
        f.write(f"# rigsync tune from {', '.join(os.path.basename(x) for x in logs)}: held-apart score "
                f"{report['held_apart']['before']['J']:.3f} -> {report['held_apart']['after']['J']:.3f} "
                f"(lower is better; {report['objective']})\n")
        yaml.safe_dump(config_with(base, best), f, sort_keys=False)
    with open(os.path.join(out, "report.json"), "w") as f:
        json.dump(report, f, indent=2)
    with open(os.path.join(out, "report.md"), "w") as f:
        hb, ha = report["held_apart"]["before"], report["held_apart"]["after"]
        f.write(f"# rigsync tune\n\nObjective: {report['objective']} (tolerance {tol} m), outages {list(gaps)} s.\n"
                f"{len(tune_cases)} windows tuned on (first half of each log), {len(held_cases)} held apart "
                f"(second half).\n\n| held apart | J | median error at gap end, m | mean NEES (2: consistent) "
                f"| misses |\n"
                f"|---|---|---|---|---|\n"
                f"| before | {hb['J']:.3f} | {hb['err_end_median_m']:.3f} | {hb['nees_end_mean']:.2f} | "
                f"{hb['reliable_misses']} |\n| after | {ha['J']:.3f} | {ha['err_end_median_m']:.3f} | "
                f"{ha['nees_end_mean']:.2f} | {ha['reliable_misses']} |\n\n| parameter | before | after |\n"
                "|---|---|---|\n" + "".join(f"| {k} | {v['before']:.4g} | {v['after']:.4g} |\n"
                                            for k, v in report["parameters"].items()))
    return report
