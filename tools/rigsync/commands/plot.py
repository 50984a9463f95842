"""`rigsync plot LOG`: top-view trajectory with the tag map; position and attitude errors vs a reference, 3-sigma."""
from __future__ import annotations

import argparse
import numpy as np


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("plot", help="trajectory with the tag map, errors against the reference (PNG)",
                              description="Top view of the fused trajectory, camera fixes and the tag map, and "
                                          "position and attitude against the reference with the filter's "
                                          "3-sigma bounds.")
    p.add_argument("log", help="rigsync LCM log")
    p.add_argument("-o", "--out", help="PNG path (default: LOG.plot.png)")
    p.add_argument("--pose", default="POSE", help="estimate channel, pose_t (default: %(default)s)")
    p.add_argument("--reference", help="reference channel of the same body (pose_t, truth_t or ins_t; default: the "
                                       "log's TRUTH; without TRUTH and without this, no error panels)")
    p.add_argument("--fix", default="FIX", help="camera fix channel (default: %(default)s)")
    p.add_argument("--rig", help="rig YAML with tags.map (tag positions in the site frame; default: none)")
    p.set_defaults(func=run)
    return p


def _quat_err_rad(q_ref, q_est):
    """Small-angle attitude error (site frame) of q_est against q_ref, rad, Nx3."""
    from ..calib.camimu import qconj, qmul, rotvec_from_q
    dq = qmul(q_est, qconj(q_ref))
    return rotvec_from_q(dq)


STARTED_SIGMA_M = 1000.0      # a position sigma above this is the filter's covariance before it started


def compare(tables: dict[str, dict[str, np.ndarray]], pose_ch: str, ref_ch: str) -> dict:
    """Errors of the estimate against the reference at the estimate's stamps (reference interpolated), from
    the filter's start on (samples whose position sigma exceeds STARTED_SIGMA_M are left out and counted)."""
    from ..export.traj import trajectory_columns
    est = tables[pose_ch]
    rt, rp, rq, _ = trajectory_columns(ref_ch_type(tables, ref_ch), tables[ref_ch])
    t = est["t_ns"]
    sig_all = np.sqrt(np.stack([est[f"cov_p_m2_{k}{k}"] for k in range(3)], 1))
    started = np.all(sig_all <= STARTED_SIGMA_M, axis=1)
    m = (t >= rt[0]) & (t <= rt[-1]) & started
    t = t[m]
    base = int(rt[0])
    rts = (rt - base) / 1e9
    ts = (t - base) / 1e9
    p_ref = np.stack([np.interp(ts, rts, rp[:, k]) for k in range(3)], 1)
    j = np.clip(np.searchsorted(rts, ts), 0, len(rts) - 1)
    q_ref = rq[j]
    p_est = np.stack([est[f"p_{c}_m"][m] for c in "xyz"], 1)
    q_est = np.stack([est[f"q_site_from_body_{c}"][m] for c in "wxyz"], 1)
    sig_p = np.sqrt(np.stack([est[f"cov_p_m2_{k}{k}"][m] for k in range(3)], 1))
    sig_a = np.sqrt(np.stack([est[f"cov_att_rad2_{k}{k}"][m] for k in range(3)], 1))
    return {"t_s": ts, "p_ref": p_ref, "p_est": p_est, "dp": p_est - p_ref, "sig_p": sig_p,
            "datt": _quat_err_rad(q_ref, q_est), "sig_att": sig_a, "ref_xy": rp[:, :2],
            "before_start": int((~started).sum())}


def error_limit(err: np.ndarray) -> float:
    """Symmetric y-limit of an error panel: from the errors themselves (their 99.5th percentile, with room),
    not from the sigma bounds, which may be huge where the filter is not yet converged."""
    a = np.abs(np.asarray(err, np.float64))
    a = a[np.isfinite(a)]
    return float(max(np.percentile(a, 99.5) * 1.5, 1e-6)) if a.size else 1.0


def ref_ch_type(tables: dict[str, dict[str, np.ndarray]], ch: str) -> str:
    cols = tables[ch]
    if "p_local_enu_x_m" in cols:
        return "ins_t"
    return "truth_t" if "moving" in cols else "pose_t"


def run(args: argparse.Namespace) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import yaml
    from .. import logread
    tables, rep, _ = logread.read_log(args.log)
    if args.pose not in tables:
        raise ValueError(f"{args.log}: no {args.pose} channel")
    ref = args.reference or ("TRUTH" if "TRUTH" in tables else None)
    if ref is not None and ref not in tables:
        raise ValueError(f"{args.log}: no {ref} channel to use as the reference")
    if ref is None:
        print(f"{args.log}: no TRUTH channel: no error panels (name a reference of the same body with "
              f"--reference; an INS on another body is not the rig's)")
        return _plot_track_only(args, tables, plt, yaml)
    if args.reference:
        print(f"reference {ref}: named with --reference (taken to be the same body as {args.pose})")
    c = compare(tables, args.pose, ref)
    if len(c["t_s"]) == 0:
        raise ValueError(f"{args.log}: no {args.pose} sample after the filter started inside {ref}'s time span")
    tags = _tags(args, yaml)
    fig = plt.figure(figsize=(12, 13))
    ax = fig.add_subplot(3, 2, (1, 3))
    ax.plot(c["ref_xy"][:, 0], c["ref_xy"][:, 1], "k-", lw=1, label=f"reference ({ref})")
    ax.plot(c["p_est"][:, 0], c["p_est"][:, 1], "-", lw=0.8, label=f"estimate ({args.pose})")
    if args.fix in tables:
        f = tables[args.fix]
        ax.plot(f["p_body_x_m"], f["p_body_y_m"], "g.", ms=3, label="camera fixes")
    _draw_tags(ax, tags)
    ax.set_aspect("equal", "datalim")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    ax.set_title("top view (site frame)")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    hz = np.linalg.norm(c["dp"][:, :2], axis=1)
    axh = fig.add_subplot(3, 2, 2)
    axh.plot(c["t_s"], hz, lw=0.8, label="horizontal error")
    axh.plot(c["t_s"], 2 * np.linalg.norm(c["sig_p"][:, :2], axis=1), "r--", lw=0.8, label="2-sigma (predicted)")
    axh.set_ylabel("m")
    axh.set_xlabel("s")
    axh.set_title(f"horizontal position error against {ref}, dashed: predicted 2-sigma")
    axh.set_ylim(0, error_limit(hz))
    axh.legend(fontsize=8)
    axh.grid(True, alpha=0.3)
    for k, (name, key, sk, scale, unit) in enumerate((("position", "dp", "sig_p", 1.0, "m"),
                                                      ("attitude", "datt", "sig_att", 180 / np.pi, "deg"))):
        a = fig.add_subplot(3, 2, 4 + 2 * k - 1 + 1) if k == 0 else fig.add_subplot(3, 1, 3)
        for j, lab in enumerate("xyz" if k == 0 else ("roll (x)", "pitch (y)", "yaw (z)")):
            line, = a.plot(c["t_s"], c[key][:, j] * scale, lw=0.7, label=lab)
            a.plot(c["t_s"], 3 * c[sk][:, j] * scale, "--", lw=0.5, color=line.get_color())
            a.plot(c["t_s"], -3 * c[sk][:, j] * scale, "--", lw=0.5, color=line.get_color())
        a.set_ylim(-error_limit(c[key] * scale), error_limit(c[key] * scale))
        a.set_title(f"{name} error against {ref}, dashed: 3-sigma")
        a.set_ylabel(unit)
        a.set_xlabel("s")
        a.legend(fontsize=8, ncol=3)
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    out = args.out or args.log + ".plot.png"
    fig.savefig(out, dpi=80)
    plt.close(fig)
    rms = np.sqrt(np.mean(c["dp"] ** 2, axis=0))
    inside = np.mean(np.all(np.abs(c["dp"]) <= 3 * c["sig_p"] + 1e-12, axis=1))
    print(f"{args.pose} vs {ref}: position rms x {rms[0]:.3f} y {rms[1]:.3f} z {rms[2]:.3f} m, "
          f"horizontal rms {np.sqrt(np.mean(hz ** 2)):.3f} m, {100 * inside:.1f}% inside 3 sigma")
    if c["before_start"]:
        print(f"  {c['before_start']} {args.pose} samples before the filter started (position sigma over "
              f"{STARTED_SIGMA_M:g} m) left out")
    print(f"wrote {out}")
    return 0


def _tags(args, yaml):
    if not args.rig:
        return []
    with open(args.rig) as f:
        rig = yaml.safe_load(f) or {}
    return [(t["id"], t["p_tag_in_site_m"]) for t in ((rig.get("tags") or {}).get("map") or [])]


def _draw_tags(ax, tags):
    """Tag squares with their ids; labels of tags close together are placed apart (alternating sides)."""
    for k, (tid, p) in enumerate(sorted(tags, key=lambda t: (t[1][0], t[1][1]))):
        ax.plot(p[0], p[1], "rs", ms=7)
        dx, dy = ((5, 5), (5, -12), (-14, 5), (-14, -12))[k % 4]
        ax.annotate(str(tid), (p[0], p[1]), textcoords="offset points", xytext=(dx, dy), fontsize=8)
    if tags:
        ax.plot([], [], "rs", label="tags")


def _plot_track_only(args, tables, plt, yaml):
    """Top view of the estimate, the fixes and the tag map, without a reference."""
    fig, ax = plt.subplots(figsize=(8, 8))
    est = tables[args.pose]
    ax.plot(est["p_x_m"], est["p_y_m"], "-", lw=0.8, label=f"estimate ({args.pose})")
    if args.fix in tables:
        f = tables[args.fix]
        ax.plot(f["p_body_x_m"], f["p_body_y_m"], "g.", ms=3, label="camera fixes")
    _draw_tags(ax, _tags(args, yaml))
    ax.set_aspect("equal", "datalim")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    ax.set_title("top view (site frame); no reference: no error panels")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    out = args.out or args.log + ".plot.png"
    fig.savefig(out, dpi=80)
    plt.close(fig)
    print(f"wrote {out}")
    return 0
