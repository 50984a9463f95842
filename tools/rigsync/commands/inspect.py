"""`rigsync inspect LOG`: per-channel counts, rates, gaps, drops, health, sync state and time residuals (text + PNG)."""
from __future__ import annotations

import argparse
import collections
import json
import os
import sys

import numpy as np


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("inspect", help="summarise a log: rates, gaps, drops, health, sync, residuals",
                              description="One-page report of a rigsync LCM log: a text summary on stdout "
                                          "(and in OUT.txt) and PNG plots (OUT.png).")
    p.add_argument("log", help="LCM log file")
    p.add_argument("-o", "--out", help="report path without extension (default: LOG.inspect)")
    p.add_argument("--no-plot", action="store_true", help="text only")
    p.add_argument("--json", action="store_true", help="also write OUT.json with the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)
    return p


SYNC_NAMES = {0: "FREE", 1: "LOCKED", 2: "HOLDOVER"}


def analyse(log: str, progress: bool = False) -> dict:
    """Per-channel statistics of a log, as a dict (also used by the tests)."""
    from .. import export, logread, outfiles
    from ..export import timefit
    outfiles.check_log(log)
    ctx = export.ExportContext(log, None, {})
    outfiles.check_events(log, export._pass_time_models(log, ctx, timefit.REFIT_TYPES, progress))
    rd = logread.LogReader(log, progress=progress)
    dec = logread.ChannelDecoder(tail=False)
    cols = collections.defaultdict(lambda: collections.defaultdict(list))
    health = {}
    health_first = {}
    types = {}
    for batch in rd.batches():
        for ch, idx in batch.channel_groups().items():
            cls = dec.type_of(batch, ch, idx)
            if cls is None:
                dec.undecodable[ch] += len(idx)
                continue
            types[ch] = cls.__name__
            c, _ = dec.decode(batch, ch, idx)
            if c is None or len(c["log_t_us"]) == 0:
                continue
            if cls.__name__ == "health_t":
                tail = dec.decoders[cls].decode_tail(batch, idx)
                log_t = c["log_t_us"]
                for k in range(len(tail["service"])):
                    if tail["service"][k] is None:
                        continue
                    key = tail["service"][k] or ch
                    names, values = tail.get("extra_names", [None] * (k + 1))[k], tail.get("extra_values")
                    extra = {} if names is None else dict(zip(names, [int(v) for v in values[k]]))
                    if key not in health_first:
                        health_first[key] = {"samples": int(tail["samples"][k]), "log_t_us": int(log_t[k])}
                    health[key] = {f: int(tail[f][k]) for f in ("samples", "bytes", "checksum_errors", "resyncs",
                                                                "dropped", "reconnects", "errors", "skipped")}
                    health[key].update(channel=tail["channel"][k], status=tail["status"][k],
                                       connected=bool(tail["connected"][k]),
                                       sync=SYNC_NAMES.get(int(tail["sync"][k])),
                                       clock_skew_ppm=float(tail["clock_skew_ppm"][k]),
                                       clock_residual_ns=float(tail["clock_residual_ns"][k]),
                                       log_t_us=int(log_t[k]), extra=extra)
            d = cols[ch]
            for f in ("log_t_us", "t_ns", "t_host_ns", "seq", "sync"):
                d[f].append(c[f])
            if cls.__name__ == "health_t":
                # several services share HEALTH, each with its own seq: drops and gaps are counted per service
                src = tail["service"]
                d["source"].append(np.array([str(x) if x is not None else "?" for x in src], object)
                                   if len(src) == len(c["seq"]) else np.full(len(c["seq"]), "?", object))
            r = ctx.refits.get(ch)
            if r is not None and r.ready:
                best, done = r.apply(c["t_dev"], c["t_host_ns"], c["t_ns"], c["sync"])
                d["resid_ns"].append(np.where(done, c["t_ns"] - best, 0))
                d["refit"].append(done)
    chans = {}
    t0_us = None
    for ch, d in cols.items():
        a = {k: np.concatenate(v) for k, v in d.items()}
        if t0_us is None or a["log_t_us"][0] < t0_us:
            t0_us = int(a["log_t_us"][0])
        chans[ch] = a
    stats = {}
    for ch, a in sorted(chans.items()):
        n = len(a["t_host_ns"])
        st = {"type": types.get(ch), "count": n}
        # arrival times: the host stamp, or the recorder's where a type leaves it 0 (innovation_t)
        host = a["t_host_ns"]
        st["arrival_from"] = "t_host_ns"
        if n and np.count_nonzero(host) < n:
            host = a["log_t_us"].astype(np.int64) * 1000
            st["arrival_from"] = "log_t_us (t_host_ns is 0)"
        th = np.sort(host)
        dt = np.diff(th) / 1e9
        dur = (th[-1] - th[0]) / 1e9 if n > 1 else 0.0
        st["duration_s"] = dur
        if n > 1 and dur > 0:
            med = float(np.median(dt))
            st["rate_hz"] = (n - 1) / dur
            st["median_interval_s"] = med
            st["arrival_gaps"] = int(np.sum(dt > max(3 * med, 1e-3)))     # bunched arrivals make these too
            st["largest_gap_s"] = float(dt.max())
        # drops and gaps from the sequence numbers (per source where several services share a channel):
        # a gap is a run of missing messages, whatever the arrival jitter
        src = a.get("source")
        drops, gaps, resets, by_src = 0, 0, 0, {}
        for name in (np.unique(src) if src is not None else [None]):
            seq = a["seq"] if name is None else a["seq"][src == name]
            ds = np.diff(seq)
            k = int(np.sum(ds[ds > 1] - 1))
            drops += k
            gaps += int(np.sum(ds > 1))
            resets += int(np.sum(ds <= 0))
            if name is not None:
                by_src[str(name)] = k
        st["seq_drops"] = drops
        st["gaps"] = gaps
        st["seq_resets"] = resets
        if by_src:
            st["seq_drops_by_source"] = by_src
        sy = a["sync"]
        st["sync_fraction"] = {SYNC_NAMES.get(int(v), str(v)): float(np.mean(sy == v)) for v in np.unique(sy)}
        st["sync_transitions"] = int(np.sum(np.diff(sy.astype(np.int64)) != 0))
        lat = (a["t_host_ns"] - a["t_ns"])[sy == 0]
        if len(lat):
            st["free_host_minus_t_ns_us"] = {"median": float(np.median(lat) / 1e3), "max": float(lat.max() / 1e3)}
        if "resid_ns" in a and a["refit"].any():
            r = a["resid_ns"][a["refit"]].astype(np.float64)
            st["online_minus_refit_ns"] = {"rms": float(np.sqrt(np.mean(r ** 2))), "p50": float(np.median(r)),
                                           "p99_abs": float(np.percentile(np.abs(r), 99)),
                                           "max_abs": float(np.abs(r).max())}
        stats[ch] = st
    losses = published_vs_recorded(chans, health_first, health)
    return {"log": log, "reader": rd.report.as_dict(), "channels": stats, "health": health, "losses": losses,
            "undecodable": dict(dec.undecodable), "pps_refit": ctx.pps.stats if ctx.pps else None,
            "_series": chans, "_t0_us": t0_us}


# published and recorded may differ by the messages in flight at the first and the last HEALTH
RECORDED_SLACK = 3


def published_vs_recorded(chans: dict, first: dict, last: dict) -> list[dict]:
    """Each service's data channel: what its HEALTH says it published between its first and its last HEALTH in the
    log against the events the log holds on that channel then (lost by the recorder, or on the way to it), and what
    its HEALTH says it lost as a receiver (rx_dropped_<CHANNEL>). One dict per finding."""
    out = []
    for svc, h in sorted(last.items()):
        f = first.get(svc)
        ch = h.get("channel")
        if f and ch and h["log_t_us"] > f["log_t_us"]:
            published = h["samples"] - f["samples"]
            t = chans.get(ch, {}).get("log_t_us")
            recorded = 0 if t is None else int(np.sum((t > f["log_t_us"]) & (t <= h["log_t_us"])))
            lost = published - recorded
            if published > 0 and lost > max(RECORDED_SLACK, 0.001 * published):
                out.append({"service": svc, "channel": ch, "published": published, "recorded": recorded,
                            "lost": lost, "what": "recorder"})
        for name, v in h.get("extra", {}).items():
            if name.startswith("rx_dropped_") and v > 0:
                out.append({"service": svc, "channel": name[len("rx_dropped_"):], "lost": v, "what": "receiver",
                            "received": h["extra"].get("rx_" + name[len("rx_dropped_"):])})
    return out


def loss_lines(res: dict) -> list[str]:
    """The loud part of the report: every message lost between a publisher and the log, or by a receiver."""
    lines = []
    for x in res.get("losses", []):
        if x["what"] == "recorder":
            lines.append(f"WARNING: {x['channel']}: {x['service']} published {x['published']} messages, the log "
                         f"recorded {x['recorded']}: {x['lost']} LOST by the recorder or on the way to it "
                         f"({100.0 * x['lost'] / x['published']:.1f} %; socket buffers too small? see "
                         f"systemd/README.md)")
        else:
            lines.append(f"WARNING: {x['service']} lost {x['lost']} {x['channel']} messages as a receiver "
                         f"(received {x['received']})")
    return lines


def summary_text(res: dict) -> str:
    lines = [f"log {res['log']}: {res['reader']['events']} events, {res['reader']['file_bytes']} bytes"]
    lines.extend(loss_lines(res))
    for s, e in res["reader"]["skipped"]:
        lines.append(f"  CORRUPT bytes {s}..{e} skipped ({e - s} bytes)")
    if res["reader"]["truncated"]:
        off, have, want = res["reader"]["truncated"]
        lines.append(f"  TRUNCATED last event at byte {off} ({have} of {want} bytes)")
    lines.append("")
    lines.append(f"{'channel':12s} {'type':16s} {'count':>8s} {'rate Hz':>9s} {'gaps':>5s} {'max gap s':>9s} "
                 f"{'drops':>6s} {'sync':24s} {'resid rms ns':>12s}")
    for ch, st in res["channels"].items():
        sync = ",".join(f"{k} {100 * v:.0f}%" for k, v in st["sync_fraction"].items())
        rr = st.get("online_minus_refit_ns", {}).get("rms")
        lines.append(f"{ch:12s} {str(st['type']):16s} {st['count']:8d} {st.get('rate_hz', 0):9.2f} "
                     f"{st.get('gaps', 0):5d} {st.get('largest_gap_s', 0):9.3f} {st['seq_drops']:6d} "
                     f"{sync:24s} {'' if rr is None else f'{rr:12.0f}'}")
    if res["health"]:
        lines.append("")
        lines.append("health (last report per service):")
        for svc, h in sorted(res["health"].items()):
            lines.append(f"  {svc}: {h['channel']} connected={h['connected']} samples={h['samples']} "
                         f"checksum_errors={h['checksum_errors']} resyncs={h['resyncs']} dropped={h['dropped']} "
                         f"reconnects={h['reconnects']} errors={h['errors']} sync={h['sync']} "
                         f"skew={h['clock_skew_ppm']:.2f} ppm status='{h['status']}'")
    if res["pps_refit"]:
        p = res["pps_refit"]
        lines.append("")
        lines.append(f"PPS re-fit: {p.get('edges')} edges, {p.get('rejected')} rejected, "
                     f"residual rms {p.get('residual_rms_ns') or 0:.0f} ns")
    if res["undecodable"]:
        lines.append(f"undecodable events: {res['undecodable']}")
    return "\n".join(lines)


def plot(res: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    series = res["_series"]
    t0 = res["_t0_us"] or 0
    fig, ax = plt.subplots(4, 1, figsize=(11, 14))
    for k, (ch, a) in enumerate(sorted(series.items())):
        t = (a["log_t_us"] - t0) / 1e6
        a = dict(a)
        if np.count_nonzero(a["t_host_ns"]) < len(a["t_host_ns"]):
            a["t_host_ns"] = a["log_t_us"].astype(np.int64) * 1000
        if len(t) > 1:
            edges = np.arange(0, max(t.max(), 1) + 1.0, 1.0)
            h, _ = np.histogram(t, edges)
            ax[0].step(edges[:-1], h, where="post", label=ch)
        ax[1].plot(t, a["sync"] + 0.02 * (k % 7), ".", ms=2, label=ch)
        if "resid_ns" in a:
            m = a["refit"]
            ax[2].plot(t[m], a["resid_ns"][m] / 1e3, ".", ms=1, label=ch)
        if len(t) > 1:
            ax[3].plot(t[1:], np.diff(a["t_host_ns"]) / 1e6, ".", ms=1, label=ch)
    ax[0].set_yscale("log")            # 200 Hz and 1 Hz channels on one panel
    ax[0].set_ylabel("messages / s")
    ax[0].set_title("message rate per channel (log scale)")
    ax[1].set_yticks([0, 1, 2], ["FREE", "LOCKED", "HOLDOVER"])
    ax[1].set_title("sync state over time")
    ax[2].set_ylabel("online - re-fit, us")
    ax[2].set_title("timestamp residual of the online fit against the two-sided re-fit")
    ax[3].set_yscale("log")
    ax[3].set_ylabel("host interval, ms")
    ax[3].set_title("arrival intervals (gaps stand out)")
    for a in ax:
        a.set_xlabel("log time, s")
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7, loc="upper right", ncol=4)
    fig.tight_layout()
    from ..outfiles import atomic_file
    with atomic_file(path, "wb") as f:
        fig.savefig(f, dpi=80, format="png")
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from ..outfiles import atomic_file, check_log, check_output_folder
    out = args.out or (args.log + ".inspect")
    check_log(args.log)
    check_output_folder(os.path.dirname(os.path.abspath(out)))      # before the work, not after it
    res = analyse(args.log, progress=not args.quiet)
    text = summary_text(res)
    print(text)
    for line in loss_lines(res):
        print(line, file=sys.stderr)
    with atomic_file(out + ".txt", "w") as f:
        f.write(text + "\n")
    if args.json:
        with atomic_file(out + ".json", "w") as f:
            json.dump({k: v for k, v in res.items() if not k.startswith("_")}, f, indent=2)
    if not args.no_plot:
        plot(res, out + ".png")
        print(f"report: {out}.txt, {out}.png")
    return 0
