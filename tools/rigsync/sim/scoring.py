"""The moving rig's log scored against its TRUTH channel: the fused pose, the INS and the camera fixes, and the plots.

All comparisons are on the rig time base (header.t_ns): TRUTH (truth_t, 100 Hz) is interpolated at each message's
t_ns. The fused pose (POSE, the IMU origin) is compared directly; the INS at its mounting point (the rig file's
`ins:` section) in the INS service's local ENU at the site origin; camera fixes (FIX, the IMU origin) directly.
"""
from __future__ import annotations

import math
import os

import numpy as np


class Truth:
    """TRUTH of a log as arrays on t_ns, with interpolation."""

    def __init__(self, msgs: list) -> None:
        msgs = sorted(msgs, key=lambda m: m.header.t_ns)
        self.t_ns = np.array([m.header.t_ns for m in msgs], np.int64)
        self.t_host_ns = np.array([m.header.t_host_ns for m in msgs], np.int64)
        self.p = np.array([m.p_m for m in msgs], float).reshape(-1, 3)
        self.v = np.array([m.v_m_s for m in msgs], float).reshape(-1, 3)
        self.w = np.array([m.w_body_rad_s for m in msgs], float).reshape(-1, 3)
        q = np.array([m.q_site_from_body for m in msgs], float).reshape(-1, 4)
        # one hemisphere, so that neighbours interpolate
        for i in range(1, len(q)):
            if np.dot(q[i], q[i - 1]) < 0:
                q[i] = -q[i]
        self.q = q
        self.in_view = np.array([m.tags_in_view for m in msgs], bool)
        self.moving = np.array([m.moving for m in msgs], bool)
        self.motion = msgs[0].motion if msgs else ""

    def __len__(self) -> int:
        return len(self.t_ns)

    def covers(self, t_ns) -> np.ndarray:
        t = np.asarray(t_ns, np.int64)
        return (t >= self.t_ns[0]) & (t <= self.t_ns[-1]) if len(self) else np.zeros(t.shape, bool)

    def _i(self, x, t_ns):
        t = (np.asarray(t_ns, np.int64) - self.t_ns[0]).astype(float)
        tt = (self.t_ns - self.t_ns[0]).astype(float)
        return np.stack([np.interp(t, tt, x[:, k]) for k in range(x.shape[1])], -1)

    def at(self, t_ns) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p (n, 3), v (n, 3), R_site_from_body (n, 3, 3)) at t_ns."""
        q = self._i(self.q, t_ns)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        return self._i(self.p, t_ns), self._i(self.v, t_ns), quat_to_rot(q)

    def nearest(self, t_ns, within_ns: int) -> np.ndarray:
        """Index of TRUTH's state nearest each instant (ties: the earlier), -1 when none lies within within_ns."""
        t = np.asarray(t_ns, np.int64)
        if not len(self) or not len(t):
            return np.full(t.shape, -1, np.int64)
        i = np.clip(np.searchsorted(self.t_ns, t, side="right"), 1, len(self) - 1)
        up, lo = self.t_ns[i] - t, t - self.t_ns[i - 1]
        best = np.where((up < lo) | (lo < 0), i, i - 1)
        d = np.abs(self.t_ns[best] - t)
        return np.where(d <= within_ns, best, -1)

    def dense(self, t_ns, factor: float = 1.5) -> np.ndarray:
        """Whether TRUTH's samples around each instant are no further apart than `factor` times their usual spacing
        (a message the loaded bus dropped leaves a gap that interpolation would bridge with a straight line)."""
        t = np.asarray(t_ns, np.int64)
        if len(self) < 2:
            return np.zeros(t.shape, bool)
        i = np.clip(np.searchsorted(self.t_ns, t), 1, len(self) - 1)
        step = np.median(np.diff(self.t_ns))
        return self.covers(t) & ((self.t_ns[i] - self.t_ns[i - 1]) <= factor * step)

    def at_host(self, t_host_ns) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As at(), for instants on the host clock (CLOCK_MONOTONIC ns: the simulators' truth files)."""
        t = np.asarray(t_host_ns, np.int64)
        i = np.clip(np.searchsorted(self.t_host_ns, t), 1, len(self) - 1)
        f = (t - self.t_host_ns[i - 1]) / np.maximum(self.t_host_ns[i] - self.t_host_ns[i - 1], 1)
        return self.at(self.t_ns[i - 1] + np.round(f * (self.t_ns[i] - self.t_ns[i - 1])).astype(np.int64))

    def intervals_out_of_view(self) -> list[tuple[int, int]]:
        """(t_ns start, t_ns end) of each camera outage (tags_in_view false)."""
        out, start = [], None
        for t, v in zip(self.t_ns, self.in_view):
            if not v and start is None:
                start = t
            elif v and start is not None:
                out.append((int(start), int(t)))
                start = None
        if start is not None:
            out.append((int(start), int(self.t_ns[-1])))
        return out


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(n, 4) w, x, y, z -> (n, 3, 3)."""
    q = np.asarray(q, float).reshape(-1, 4)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def rot_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle of R_a^T R_b, deg, per row."""
    d = np.einsum("nji,njk->nik", R_a, R_b)
    c = np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    return np.degrees(np.arccos(c))


def small_angles_deg(R_true: np.ndarray, R_est: np.ndarray) -> np.ndarray:
    """Attitude error as site-frame small angles (E, N, U axes), deg: R_est R_true^T ~ I + [e]x."""
    d = np.einsum("nij,nkj->nik", R_est, R_true)
    return np.degrees(0.5 * np.stack([d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0], d[:, 1, 0] - d[:, 0, 1]], -1))


def read_log(path: str, channels: tuple[str, ...] = ("TRUTH", "POSE", "INS", "FIX", "TAGS", "IMU")) -> dict:
    """Decoded messages by channel (lcm EventLog; CAMERA is left out: its pixels are megabytes)."""
    import lcm

    import rigsync
    types = {"TRUTH": rigsync.truth_t, "POSE": rigsync.pose_t, "INS": rigsync.ins_t, "FIX": rigsync.camera_fix_t,
             "TAGS": rigsync.tag_detections_t, "IMU": rigsync.imu_t}
    out = {c: [] for c in channels}
    for ev in lcm.EventLog(path, "r"):
        if ev.channel in out:
            try:
                out[ev.channel].append(types[ev.channel].decode(ev.data))
            except ValueError:
                continue
    return out


def tolerance_m(default: float = 0.25) -> float:
    """The estimator's output tolerance (tuning output.tolerance_m: what `reliable` promises, horizontal 2 sigma)."""
    return default


def score(msgs: dict, rig_yaml: str | None = None) -> dict:
    """Every figure of the demo's summary (see summary_lines), and the aligned series for the plots."""
    tr = Truth(msgs["TRUTH"])
    res = {"truth": tr, "truth_path_m": float(np.linalg.norm(np.diff(tr.p, axis=0), axis=1).sum()) if len(tr) else 0}
    # each fused pose against TRUTH's nearest state within 10 ms, as evo matches stamps (TRUTH is at the IMU's
    # samples, POSE too: the nearest is the same instant unless the bus dropped it), so evo's APE on the TUM export
    # gives the same RMS
    poses = sorted(msgs.get("POSE", []), key=lambda m: m.header.t_ns)
    j = tr.nearest([m.header.t_ns for m in poses], 10_000_000)
    poses = [m for m, k in zip(poses, j) if k >= 0]
    j = j[j >= 0]
    if poses:
        t = np.array([m.header.t_ns for m in poses], np.int64)
        p = np.array([m.p_m for m in poses], float)
        R = quat_to_rot(np.array([m.q_site_from_body for m in poses], float))
        pt, Rt = tr.p[j], quat_to_rot(tr.q[j] / np.linalg.norm(tr.q[j], axis=1, keepdims=True))
        e = p - pt
        eh = np.linalg.norm(e[:, :2], axis=1)
        e3 = np.linalg.norm(e, axis=1)
        rel = np.array([m.reliable for m in poses], bool)
        s2 = np.array([m.horiz_err_2sigma_m for m in poses], float)
        tol = tolerance_m()
        dt = np.diff(t, append=t[-1]) / 1e9
        ends = []
        for a, b in tr.intervals_out_of_view():
            i = int(np.searchsorted(t, b)) - 1
            if 0 <= i < len(t) and t[i] >= a:
                inside = (t >= a) & (t <= b)
                after = np.nonzero((t > b) & rel)[0]
                ends.append({"start_ns": a, "end_ns": b, "err_m": float(e3[i]), "err_h_m": float(eh[i]),
                             "two_sigma_m": float(s2[i]), "reliable_at_end": bool(rel[i]),
                             "reliable_dropped": bool((~rel[inside]).any()),
                             "recovered_after_s": float((t[after[0]] - b) / 1e9) if len(after) else None,
                             "left_s": float((t[-1] - b) / 1e9)})
        res["pose"] = {"t_ns": t, "e": e, "e_h": eh, "e3": e3, "two_sigma": s2, "reliable": rel, "p": p,
                       "att_deg": small_angles_deg(Rt, R), "n": len(t), "rms_m": float(np.sqrt(np.mean(e3 ** 2))),
                       "max_m": float(e3.max()), "rms_h_m": float(np.sqrt(np.mean(eh ** 2))),
                       "reliable_s": float(dt[rel].sum()), "span_s": float((t[-1] - t[0]) / 1e9),
                       "reliable_wrong": int((rel & (eh > tol)).sum()), "tolerance_m": tol,
                       "outside_2sigma": float(np.mean(eh > s2)), "outage_ends": ends,
                       "att_rms_deg": float(np.sqrt(np.mean(rot_angle_deg(Rt, R) ** 2)))}
    ins = [m for m in msgs.get("INS", []) if m.has_local and tr.covers(m.header.t_ns)]
    if ins:
        from . import motion
        R_b_ins, l_ins = np.eye(3), np.zeros(3)
        if rig_yaml and os.path.exists(rig_yaml):
            _, _, R_b_ins, l_ins = motion.load_mounting(rig_yaml)
        t = np.array([m.header.t_ns for m in ins], np.int64)
        pt, _, Rt = tr.at(t)
        p_ins_true = pt + Rt @ l_ins
        p = np.array([m.p_local_enu_m for m in ins], float)
        e = p - p_ins_true
        hdg_true = np.array([motion.heading_roll_pitch(Ri @ R_b_ins)[0] for Ri in Rt])
        dh = (np.array([m.heading_deg for m in ins]) - hdg_true + 180.0) % 360.0 - 180.0
        res["ins"] = {"t_ns": t, "p": p, "e": e, "e_h": np.linalg.norm(e[:, :2], axis=1), "heading_err_deg": dh,
                      "rms_m": float(np.sqrt(np.mean(np.sum(e ** 2, 1)))),
                      "max_m": float(np.linalg.norm(e, axis=1).max()),
                      "heading_rms_deg": float(np.sqrt(np.mean(dh ** 2))), "heading_max_deg": float(np.abs(dh).max()),
                      "lever_m": l_ins}
    fixes = [m for m in msgs.get("FIX", []) if tr.covers(m.header.t_ns)]
    if fixes:
        t = np.array([m.header.t_ns for m in fixes], np.int64)
        p = np.array([m.p_body_m for m in fixes], float)
        pt, _, _ = tr.at(t)
        e = np.linalg.norm(p - pt, axis=1)
        res["fix"] = {"t_ns": t, "p": p, "e": e, "median_m": float(np.median(e)), "max_m": float(e.max()),
                      "sigma_m": float(np.median([math.sqrt(max(0.0, np.trace(np.reshape(m.cov_p_m2, (3, 3)))))
                                                  for m in fixes]))}
    return res


def summary_lines(res: dict, camera_note: str = "") -> list[str]:
    tr = res["truth"]
    lines = [f"TRUTH: {len(tr)} states of the {tr.motion} run, path {res['truth_path_m']:.1f} m, "
             f"{len(tr.intervals_out_of_view())} camera outages"
             + (f" ({', '.join(f'{(b - a) / 1e9:.0f} s' for a, b in tr.intervals_out_of_view())})"
                if tr.intervals_out_of_view() else "") + (f"; {camera_note}" if camera_note else "")]
    f = res.get("fix")
    if f:
        lines.append(f"FIX: {len(f['t_ns'])} camera fixes against TRUTH: position error median "
                     f"{f['median_m'] * 100:.1f} cm, max {f['max_m'] * 100:.1f} cm (stated 1-sigma median "
                     f"{f['sigma_m'] * 100:.1f} cm)")
    p = res.get("pose")
    if p:
        lines.append(f"POSE vs TRUTH: {p['n']} fused poses over {p['span_s']:.0f} s: position error RMS "
                     f"{p['rms_m'] * 100:.2f} cm (horizontal {p['rms_h_m'] * 100:.2f} cm), "
                     f"max {p['max_m'] * 100:.1f} cm; "
                     f"attitude RMS {p['att_rms_deg']:.2f} deg")
        lines.append(f"  reliable {p['reliable_s']:.1f} s of {p['span_s']:.1f} s "
                     f"({100 * p['reliable_s'] / max(p['span_s'], 1e-9):.0f} %); reliable but wrong (horizontal error "
                     f"> {p['tolerance_m']:.2f} m while reliable): {p['reliable_wrong']} poses; horizontal error "
                     f"beyond "
                     f"the stated 2-sigma: {100 * p['outside_2sigma']:.1f} % of poses")
        for k, o in enumerate(p["outage_ends"], 1):
            lines.append(f"  outage {k} ({(o['end_ns'] - o['start_ns']) / 1e9:.1f} s): error at its end "
                         f"{o['err_m'] * 100:.1f} cm (horizontal {o['err_h_m'] * 100:.1f} cm, stated 2-sigma "
                         f"{o['two_sigma_m'] * 100:.1f} cm); reliable {'dropped' if o['reliable_dropped'] else 'held'}"
                         + (f", reliable again {o['recovered_after_s']:.1f} s after its end"
                            if o["recovered_after_s"] is not None and o["reliable_dropped"] else
                            "" if o["recovered_after_s"] is not None else
                            f", not reliable again in the {o['left_s']:.1f} s left of the run"))
        if p["n"]:
            last = p["e3"][-1]
            lines.append(f"POSE: {p['n']} fused poses; last {last * 100:.1f} cm from the true position")
    else:
        lines.append("POSE: none (the estimator waits for its first camera fix)")
    i = res.get("ins")
    if i:
        lever = ", ".join(f"{x:+.2f}" for x in i["lever_m"])
        lines.append(f"INS vs TRUTH (at its mounting point, lever arm {lever} m): {len(i['t_ns'])} outputs, position "
                     f"error RMS {i['rms_m'] * 100:.1f} cm, max {i['max_m'] * 100:.1f} cm; "
                     f"heading error RMS {i['heading_rms_deg']:.3f} deg, max {i['heading_max_deg']:.3f} deg")
    return lines


def _save(fig, ax, title: str, path: str, paths: list, legend: dict | None = None) -> None:
    import matplotlib.pyplot as plt
    ax.set_title(title)
    ax.legend(**(legend or {"fontsize": 8}))
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    paths.append(path)


def plots(res: dict, out_dir: str) -> list[str]:
    """Top view (truth, INS, POSE, fixes), horizontal error with its stated 2-sigma, attitude error: PNG paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tr = res["truth"]
    t0 = tr.t_ns[0]
    paths = []
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot(tr.p[:, 0], tr.p[:, 1], "k-", lw=2, label="TRUTH")
    if "ins" in res:
        ax.plot(res["ins"]["p"][:, 0], res["ins"]["p"][:, 1], "g-", lw=1, label="INS (its mounting point)")
    if "pose" in res:
        ax.plot(res["pose"]["p"][:, 0], res["pose"]["p"][:, 1], "b-", lw=1, label="POSE (fused)")
    if "fix" in res:
        ax.plot(res["fix"]["p"][:, 0], res["fix"]["p"][:, 1], "r+", ms=8, label="FIX (camera)")
    for a, b in tr.intervals_out_of_view():
        m = (tr.t_ns >= a) & (tr.t_ns <= b)
        ax.plot(tr.p[m, 0], tr.p[m, 1], color="orange", lw=4, alpha=0.5)
    ax.plot([], [], color="orange", lw=4, alpha=0.5, label="camera outage")
    ax.set_aspect("equal")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    _save(fig, ax, f"{tr.motion} run: top view (site ENU)", os.path.join(out_dir, "demo-top.png"), paths,
          {"loc": "upper right", "fontsize": 8})
    if "pose" in res:
        p = res["pose"]
        ts = (p["t_ns"] - t0) / 1e9
        fig, ax = plt.subplots(figsize=(10, 4.5))
        ax.plot(ts, p["e_h"] * 100, "b-", label="POSE horizontal error")
        ax.plot(ts, p["two_sigma"] * 100, "r--", label="stated 2-sigma (horizontal)")
        ax.axhline(p["tolerance_m"] * 100, color="gray", ls=":", label="reliable tolerance")
        ax.fill_between(ts, 0, 1, where=~p["reliable"], transform=ax.get_xaxis_transform(), color="red", alpha=0.1,
                        label="not reliable")
        for a, b in tr.intervals_out_of_view():
            ax.axvspan((a - t0) / 1e9, (b - t0) / 1e9, color="orange", alpha=0.2)
        ax.set_xlabel("s since TRUTH's start")
        ax.set_ylabel("cm")
        ax.set_yscale("symlog", linthresh=1.0)
        # a filter that has not converged states metres: the axis shows the errors, not the start-up's sigma
        ax.set_ylim(0, max(100.0, 3 * float(p["e_h"].max()) * 100, 4 * p["tolerance_m"] * 100))
        _save(fig, ax, "fused pose against truth (orange: camera outages)", os.path.join(out_dir, "demo-error.png"),
              paths)
        fig, ax = plt.subplots(figsize=(10, 4))
        for k, (name, c) in enumerate((("about east", "r"), ("about north", "g"), ("about up (yaw)", "b"))):
            ax.plot(ts, p["att_deg"][:, k], c, label=f"POSE {name}")
        if "ins" in res:
            ax.plot((res["ins"]["t_ns"] - t0) / 1e9, -res["ins"]["heading_err_deg"], "k.", ms=2,
                    label="INS yaw (minus its heading error)")
        for a, b in tr.intervals_out_of_view():
            ax.axvspan((a - t0) / 1e9, (b - t0) / 1e9, color="orange", alpha=0.2)
        ax.set_xlabel("s since TRUTH's start")
        ax.set_ylabel("attitude error, deg")
        _save(fig, ax, "attitude against truth (site-frame small angles)", os.path.join(out_dir, "demo-attitude.png"),
              paths)
    return paths
