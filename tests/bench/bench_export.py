#!/usr/bin/env python3
"""Export benchmark: throughput and peak memory of rigsync's reader/export on a >= 1 GB simulated log vs naive."""
import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tests", "integration"))


def make_log(path, target_bytes, seed=1):
    """IMU 200 Hz, POSE 100 Hz (fixed-layout, written with numpy), INS 10 Hz and PPS 1 Hz (lcm-gen encoded)."""
    import numpy as np
    import rigsync
    import conftest_tools as ct
    from rigsync.logwrite import write_events
    rng = np.random.default_rng(seed)
    block_s = 10
    h = 5_000_000_000
    open(path, "wb").close()
    k_imu = k_pose = k_ins = 0
    while os.path.getsize(path) < target_bytes:
        n = 200 * block_s
        t = h + np.arange(n) * 5_000_000 + rng.integers(0, 200_000, n)
        t_dev = k_imu + np.arange(n)
        cols = ct.imu_columns(t, rng.normal(0, 0.01, (n, 3)), rng.normal(0, 0.05, (n, 3)) + [0, 0, 9.81],
                              t_ns=t - 300_000)
        cols[("header", "t_dev")] = t_dev
        cols[("header", "seq")] = t_dev
        ct.write_fast_log(path, "IMU", rigsync.imu_t, cols, t, append=True)
        k_imu += n
        m = 100 * block_s
        tp = h + np.arange(m) * 10_000_000
        ct.write_fast_log(path, "POSE", rigsync.pose_t, {
            ("header", "t_ns"): tp, ("header", "t_host_ns"): tp, ("header", "seq"): k_pose + np.arange(m),
            "p_m": rng.normal(0, 1, (m, 3)), "q_site_from_body": [1.0, 0, 0, 0], "cov_p_m2": np.eye(3).ravel() * 0.01},
            tp + 1_000_000, append=True)
        k_pose += m
        slow = []
        for j in range(10 * block_s):
            ti = h + j * 100_000_000
            msg = rigsync.ins_t()
            msg.header.t_ns, msg.header.t_host_ns, msg.header.t_dev, msg.header.seq = ti, ti, ti // 100_000, k_ins
            msg.blocks, msg.nblocks = ["attitude"], 1
            slow.append((ti, "INS", msg.encode()))
            k_ins += 1
        for j in range(block_s):
            edge = h + j * 1_000_000_000
            p = rigsync.pps_t()
            p.header.t_host_ns, p.edge_host_ns, p.gps_s, p.source = edge, edge, 1_400_000_000 + edge // 10**9, "bench"
            slow.append((edge, "PPS", p.encode()))
        write_events(path, slow, epoch_us=0, sort=False, append=True)
        h += block_s * 1_000_000_000
    return os.path.getsize(path)


# ---------------------------------------------------------------------------------------------------------------
# exported times against the simulator's truth: a whole-rig simulated log (`rigsync sim`) exported to every format


def truth_instants(sim_dir, out):
    """{channel: (exported t_ns, online t_ns, true ns on the exported sample's base, true ns on the online base)}
    from the parquet export in out and the truth files in sim_dir (int64 arrays, samples the truth knows)."""
    import csv
    import numpy as np
    import pandas as pd
    from rigsync.sim import camera as simcam
    from rigsync.sim import pps as pps_sim
    model, _ = pps_sim.load_truth(os.path.join(sim_dir, "pps-truth.json"))
    gps = np.vectorize(model.gps_of_host_ns_int, otypes=[np.int64])
    res = {}

    def add(ch, df, true_host):
        ok = true_host >= 0
        df, true_host = df[ok], true_host[ok]
        if not len(df):
            return
        # the online time is on GPS when LOCKED/HOLDOVER, else on the host clock; the exported one on GPS when
        # its sync says so or when it was mapped from FREE (t_gps_mapped), else on the host clock
        on_gps = df["sync"].to_numpy() != 0
        ex_gps = on_gps | (df["t_free_mapped"].to_numpy() if "t_free_mapped" in df else False)
        tg = gps(true_host)
        res[ch] = (df["t_ns"].to_numpy(), df["t_ns_online"].to_numpy(), np.where(ex_gps, tg, true_host),
                   np.where(on_gps, tg, true_host))

    pq = os.path.join(out, "parquet")
    if os.path.exists(os.path.join(pq, "IMU.parquet")):
        imu = pd.read_parquet(os.path.join(pq, "IMU.parquet"))
        with open(os.path.join(sim_dir, "dmu11-truth.csv")) as f:
            rows = list(csv.DictReader(f))
        by_k = {int(r["k"]): int(r["t_sample_ns"]) for r in rows}
        c0 = int(imu["counter"].iloc[0])
        k0 = next(int(r["k"]) for r in rows if r["status"] != "unplugged" and int(r["counter"]) == c0)
        k = imu["t_dev"].to_numpy() - imu["t_dev"].iloc[0] + k0
        m = k >= 400                               # the first 2 s: the online envelope is still forming
        add("IMU", imu[m], np.array([by_k.get(int(x), -1) for x in k[m]], np.int64))
    if os.path.exists(os.path.join(pq, "INS.parquet")):
        ins = pd.read_parquet(os.path.join(pq, "INS.parquet")).iloc[20:]
        with open(os.path.join(sim_dir, "rovins-truth.csv")) as f:
            by_k = {int(r["k"]): int(r["t_sample_ns"]) for r in csv.DictReader(f)}
        add("INS", ins, np.array([by_k.get(int(c), -1) for c in ins["counter"]], np.int64))
    if os.path.exists(os.path.join(pq, "CAMERA.parquet")):
        cam = pd.read_parquet(os.path.join(pq, "CAMERA.parquet"), columns=None).iloc[3:]
        by_id = {r["frame_id"]: simcam.truth_mid_exposure_ns(r)
                 for r in simcam.read_truth(os.path.join(sim_dir, "camera-truth.csv"))}
        add("CAMERA", cam, np.array([by_id.get(int(f), -1) for f in cam["frame_id"]], np.int64))
    return res


def truth_table(res):
    """Lines: per channel, median / p99 / max |error| of the exported and the online times, us."""
    import numpy as np
    lines = [f"{'channel':8s} {'n':>6s}  {'exported med/p99/max us':>28s}   {'online med/p99/max us':>28s}  verdict"]
    worse = []
    for ch, (t, on, tr_ex, tr_on) in sorted(res.items()):
        e = np.abs(t - tr_ex) / 1e3
        o = np.abs(on - tr_on) / 1e3
        q = lambda a: (np.median(a), np.percentile(a, 99), a.max())
        qe, qo = q(e), q(o)
        bad = any(a > b + 0.05 for a, b in zip(qe, qo))          # no worse on median, p99 and max (0.05 us: print)
        if bad:
            worse.append(ch)
        lines.append(f"{ch:8s} {len(e):6d}  {qe[0]:8.2f} {qe[1]:9.2f} {qe[2]:9.2f}   {qo[0]:8.2f} {qo[1]:9.2f} "
                     f"{qo[2]:9.2f}  {'WORSE' if bad else 'ok'}")
    return lines, worse


def truth_bench(sim_dir, sim_seconds):
    from rigsync import export
    if sim_seconds > 0:
        subprocess.run(["rigsync", "sim", "--duration", str(sim_seconds), "--out", sim_dir], check=True,
                       stdout=subprocess.DEVNULL)
    out = os.path.join(sim_dir, "export")
    t0 = time.perf_counter()
    man = export.export(os.path.join(sim_dir, "rig.lcm"), out, list(export.FORMATS))
    dt = time.perf_counter() - t0
    lines, worse = truth_table(truth_instants(sim_dir, out))
    print(f"bench_export --truth: {sim_dir}/rig.lcm exported to {', '.join(export.FORMATS)} in {dt:.1f} s "
          f"(load average {os.getloadavg()[0]:.1f}); |t - truth| per channel:")
    print("\n".join(lines))
    for ch, c in sorted(man["channels"].items()):
        cr = c["clock_refit"]
        if cr.get("segment_checks"):
            kept = cr["segments_online_kept"]
            print(f"  {ch}: {cr['segments']} segments, {kept} kept online, {cr['outlier_samples']} outliers")
    bad = file_checks(out, man)
    return 1 if worse or bad else 0


def file_checks(out, man):
    """Prints the checks the analysis teams make on the files; returns the number that failed."""
    import json as js

    import jsonschema
    import numpy as np
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    failed = 0
    spans = {}
    # MCAP: every message against its schema
    proto, dec, val, n, invalid, t = DecoderFactory(), {}, {}, 0, 0, []
    with open(os.path.join(out, "mcap", "rigsync.mcap"), "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages():
            n += 1
            t.append(msg.log_time)
            try:
                if ch.message_encoding == "json":
                    if schema.id not in val:
                        val[schema.id] = jsonschema.Draft202012Validator(js.loads(schema.data))
                    val[schema.id].validate(js.loads(msg.data))
                else:
                    if schema.id not in dec:
                        dec[schema.id] = proto.decoder_for("protobuf", schema)
                    dec[schema.id](msg.data)
            except Exception:          # noqa: BLE001 - counted
                invalid += 1
    spans["mcap"] = np.array(t, np.int64)
    print(f"  mcap: {n} messages, {invalid} invalid against their schema")
    failed += invalid > 0
    # rosbag2: every message deserialised with the bag's own definitions, every channel present
    ts = get_typestore(Stores.ROS2_HUMBLE)
    topics, t, n_bad = {}, [], 0
    with Reader(os.path.join(out, "rosbag2")) as r:
        for c in r.connections:
            if c.msgtype.startswith("rigsync_msgs/"):
                ts.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        for conn, tt, raw in r.messages():
            try:
                ts.deserialize_cdr(raw, conn.msgtype)
            except Exception:          # noqa: BLE001 - counted
                n_bad += 1
            topics[conn.topic] = topics.get(conn.topic, 0) + 1
            t.append(tt)
    spans["rosbag2"] = np.array(t, np.int64)
    missing = [ch for ch in man["channels"] if "/rigsync/" + ch not in topics]
    print(f"  rosbag2: {sum(topics.values())} messages, {n_bad} not deserialised, {len(topics)} topics; "
          f"channels missing: {missing or 'none'}")
    failed += n_bad > 0 or bool(missing)
    # one time base per file
    for name in os.listdir(os.path.join(out, "tum")):
        a = np.loadtxt(os.path.join(out, "tum", name), comments="#", ndmin=2)
        spans["tum/" + name] = (a[:, 0] * 1e9).astype(np.int64)
    for sub in ("imu0", "cam0"):
        pth = os.path.join(out, "euroc", "mav0", sub, "data.csv")
        if os.path.exists(pth):
            spans["euroc/" + sub] = np.loadtxt(pth, delimiter=",", comments="#", usecols=0, dtype=np.int64, ndmin=1)
    for name, tt in sorted(spans.items()):
        gps = bool(len(tt)) and bool(tt.min() > 10**18)
        span = (tt.max() - tt.min()) / 1e9 if len(tt) else 0.0
        ok = gps and span < 3600
        failed += not ok
        print(f"  {name}: {len(tt)} times, span {span:.1f} s, {'GPS' if gps else 'NOT ALL GPS'}")
    tb = man["time_base"]
    print(f"  time base {tb['base']}: {tb['free_samples_mapped']} FREE samples mapped onto GPS, "
          f"{tb['free_samples_unmapped']} unmapped (left out of {tb['unmapped_left_out_of'] or 'nothing'})")
    ape = man.get("tum", {}).get("ape", {})
    if ape:
        ref = man["tum"]["ape_reference"]["channel"]
        for ch, a in ape.items():
            r = subprocess.run(["evo_ape", "tum", os.path.join(out, "tum", f"{ref}.txt"),
                                os.path.join(out, "tum", f"{ch}.txt"), "--t_max_diff", "0.005", "--no_warnings"],
                               capture_output=True, text=True)
            line = [x for x in r.stdout.splitlines() if x.strip().startswith("rmse")]
            print(f"  APE {ch} vs {ref}: rigsync {a['rmse_m']:.6f} m, evo_ape {line[0].split()[1] if line else '?'}")
    else:
        print(f"  APE: {man.get('tum', {}).get('ape_note')}")
    return failed


def _child(mode, log, out):
    """One measurement in a fresh process, so that its peak RSS is its own."""
    t0 = time.perf_counter()
    n = 0
    if mode == "rigsync-decode":
        from rigsync import logread
        rd = logread.LogReader(log)
        dec = logread.ChannelDecoder()
        for b in rd.batches():
            for ch, idx in b.channel_groups().items():
                cols, _ = dec.decode(b, ch, idx)
                n += len(cols["t_ns"]) if cols else 0
    elif mode == "rigsync-export":
        from rigsync import export
        man = export.export(log, out, ["parquet"], refit=True)
        n = sum(c["messages"] for c in man["channels"].values())
    elif mode == "naive-decode" or mode == "naive-export":
        import lcm
        import rigsync
        by_fp = {getattr(rigsync, t)._get_packed_fingerprint(): getattr(rigsync, t) for t in rigsync.LCM_TYPE_NAMES}
        rows = {}
        for ev in lcm.EventLog(log, "r"):
            cls = by_fp.get(ev.data[:8])
            if cls is None:
                continue
            m = cls.decode(ev.data)
            n += 1
            if mode == "naive-export":
                h = m.header
                r = [h.t_ns, h.t_host_ns, h.t_dev, h.seq, h.sync]
                for s in cls.__slots__[1:]:
                    v = getattr(m, s)
                    if isinstance(v, (list, tuple)):
                        r.extend(v)
                    else:
                        r.append(v)
                rows.setdefault(ev.channel, []).append(r)
        if mode == "naive-export":
            import pandas as pd
            os.makedirs(out, exist_ok=True)
            for ch, rr in rows.items():
                pd.DataFrame(rr).rename(columns=str).to_parquet(os.path.join(out, ch + ".parquet"))
    dt = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"mode": mode, "messages": n, "seconds": dt, "peak_rss_bytes": peak}))


def measure(mode, log, out):
    r = subprocess.run([sys.executable, __file__, "--child", mode, log, out], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{mode} failed: {r.stderr[-2000:]}")
    res = json.loads(r.stdout.strip().splitlines()[-1])
    size = os.path.getsize(log)
    res["log_bytes"] = size
    res["msgs_per_s"] = res["messages"] / res["seconds"]
    res["mb_per_s"] = size / 1e6 / res["seconds"]
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--child", nargs=3, metavar=("MODE", "LOG", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--gb", type=float, default=1.0, help="size of the large log, GB (default 1)")
    ap.add_argument("--small-mb", type=float, default=128, help="log size the naive loop runs on, MB")
    ap.add_argument("--no-naive-full", action="store_true",
                    help="skip the naive decode loop on the large log (it takes about a minute per GB)")
    ap.add_argument("--dir", help="work directory (default a temporary one, removed after)")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--truth", metavar="SIM_DIR", help="instead: export the `rigsync sim` log in SIM_DIR (its rig.lcm "
                                                       "and truth files) to every format and print, per channel, "
                                                       "the exported and the online times against the truth")
    ap.add_argument("--sim-seconds", type=float, default=0,
                    help="with --truth: first run `rigsync sim --duration N --out SIM_DIR` (default 0: use SIM_DIR)")
    a = ap.parse_args()
    if a.child:
        return _child(*a.child)
    if a.truth:
        return truth_bench(a.truth, a.sim_seconds)
    with tempfile.TemporaryDirectory(dir=a.dir) as d:
        big, small = os.path.join(d, "big.lcm"), os.path.join(d, "small.lcm")
        t0 = time.perf_counter()
        make_log(small, int(a.small_mb * 1e6))
        make_log(big, int(a.gb * 1e9))
        print(f"bench_export: simulated logs {os.path.getsize(small) / 1e6:.0f} MB and "
              f"{os.path.getsize(big) / 1e9:.2f} GB in {time.perf_counter() - t0:.0f} s", flush=True)
        runs = []
        for mode, log in (("rigsync-decode", small), ("naive-decode", small), ("rigsync-export", small),
                          ("naive-export", small), ("rigsync-decode", big), ("rigsync-export", big)) + \
                ((("naive-decode", big),) if not a.no_naive_full else ()):
            r = measure(mode, log, os.path.join(d, "out_" + mode))
            runs.append(r)
            print(f"  {r['mode']:15s} {r['log_bytes'] / 1e6:8.0f} MB  {r['messages']:9d} msgs  {r['seconds']:7.1f} s  "
                  f"{r['msgs_per_s'] / 1e3:8.1f} kmsg/s  {r['mb_per_s']:7.1f} MB/s  "
                  f"peak {r['peak_rss_bytes'] / 1e6:6.0f} MB",
                  flush=True)
        by = {(r["mode"], r["log_bytes"]): r for r in runs}
        s = os.path.getsize(small)
        b = os.path.getsize(big)
        naive_dec = by.get(("naive-decode", b), by[("naive-decode", s)])
        speed_dec = by[("rigsync-decode", b)]["msgs_per_s"] / naive_dec["msgs_per_s"]
        # the naive export keeps every row in memory (about 7 bytes of RSS per byte of log): it runs on the
        # small log only; its per-message rate does not depend on the log size
        speed_exp = by[("rigsync-export", b)]["msgs_per_s"] / by[("naive-export", s)]["msgs_per_s"]
        speed_exp_small = by[("rigsync-export", s)]["msgs_per_s"] / by[("naive-export", s)]["msgs_per_s"]
        mem_ratio = by[("rigsync-export", b)]["peak_rss_bytes"] / by[("rigsync-export", s)]["peak_rss_bytes"]
        print(f"bench_export: decode {speed_dec:.1f}x the naive loop on {naive_dec['log_bytes'] / 1e6:.0f} MB; "
              f"parquet export {speed_exp:.1f}x the naive rate ({speed_exp_small:.1f}x on the small log, where "
              f"start-up costs weigh); export peak memory {b / s:.1f}x larger log -> {mem_ratio:.2f}x memory")
        if a.json:
            with open(a.json, "w") as f:
                json.dump({"runs": runs, "speedup_decode": speed_dec, "speedup_export": speed_exp,
                           "memory_ratio_big_vs_small": mem_ratio}, f, indent=2)


if __name__ == "__main__":
    sys.exit(main())
