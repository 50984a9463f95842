"""Export a rigsync LCM log to analysis formats, streaming, after a two-sided re-fit of every clock model."""
from __future__ import annotations

import collections
import datetime
import json
import os

import numpy as np

from .. import logread, outfiles
from . import camfit, timefit

FORMATS = ("parquet", "csv", "euroc", "tum", "mcap", "rosbag2")

TIME_NOTE = ("t_ns: best time of the sample on the rig time base (re-fitted offline where t_refit is true, "
             "else the online value), GPS time for every sample the log's PPS mapping covers: a sample stamped "
             "before lock (sync FREE, host clock) is mapped onto GPS offline where t_free_mapped is true; "
             "t_ns_online: as the service stamped it (causal online fit, host clock when sync is FREE); "
             "t_host_ns: host arrival; t_dev: device clock.")
# a t_ns below this (1983 as GPS time; 3 years of host uptime) is on the host clock, whatever its sync says
HOST_BASE_BELOW_NS = 10**17
# formats whose files must hold one time base: a FREE sample that cannot be mapped onto GPS is left out of them
ONE_TIME_BASE = ("tum", "euroc", "mcap", "rosbag2")


def _writer_class(fmt):
    if fmt == "parquet":
        from .tables import ParquetWriter
        return ParquetWriter
    if fmt == "csv":
        from .tables import CsvWriter
        return CsvWriter
    if fmt == "tum":
        from .traj import TumWriter
        return TumWriter
    if fmt == "euroc":
        from .traj import EurocWriter
        return EurocWriter
    if fmt == "mcap":
        from .mcapout import McapWriter
        return McapWriter
    if fmt == "rosbag2":
        from .rosbag2out import Rosbag2Writer
        return Rosbag2Writer
    raise ValueError(f"unknown export format {fmt!r} (choose from {', '.join(FORMATS)})")


class ExportContext:
    """What every writer may need: options, channel types, the time re-fit, the log report."""

    def __init__(self, log: str, out: str, options: dict | None) -> None:
        self.log = log
        self.out = out
        self.options = options          # dict: camera_yaml, reference, ...
        self.channel_types = {}         # channel -> type name
        self.refits = {}                # channel -> DeviceClockRefit
        self.pps = None
        self.report = None
        self.any_gps = False            # a sample of the log is on GPS time (sync LOCKED or HOLDOVER)
        self.base = "host"              # the time base of the exported files: "gps" or "host"


def _pass_time_models(log, ctx, refit_types, progress, index=None, refit=True):
    """Pass 1: per-bin aggregates of every re-fittable channel, the camera frames' clock pairs, the camera
    services' HEALTH and all PPS edges (bounded memory); index (a logread.LogIndex) records where the events
    are, for pass 2."""
    rd = logread.LogReader(log, progress=progress)
    dec = logread.ChannelDecoder(tail=False)
    pps = timefit.PpsRefit()
    have_pps = False
    health = camfit.CameraHealth()
    cameras = {}
    copies = {}
    for batch in rd.batches(index):
        for ch, idx in batch.channel_groups().items():
            cls = dec.type_of(batch, ch, idx)
            if cls is None:
                continue
            name = cls.__name__
            if not ctx.any_gps:
                h, _ = dec.decode(batch, ch, idx, only=["header"])
                ctx.any_gps = h is not None and bool(np.any(h["sync"] != timefit.SYNC_FREE))
            if name == "pps_t":
                cols, _ = dec.decode(batch, ch, idx, only=["edge_host_ns", "gps_s"])
                pps.add(cols["edge_host_ns"], cols["gps_s"])
                have_pps = True
            elif not refit:
                continue
            elif name in refit_types:
                cols, _ = dec.decode(batch, ch, idx, only=["header"])
                if ch not in ctx.refits:
                    ctx.refits[ch] = timefit.DeviceClockRefit(ch)
                ctx.refits[ch].add(cols["t_dev"], cols["t_host_ns"], cols["t_ns"], cols["sync"])
            elif name == "image_t":
                cols, tail = _decode_with_tail(dec, batch, ch, idx, cls, ["exposure_us", "trigger_seq"])
                if ch not in cameras:
                    cameras[ch] = ctx.refits[ch] = camfit.CameraFrameRefit(ch)
                cameras[ch].add(cols["t_dev"], cols["t_host_ns"], cols["t_ns"], cols["sync"],
                                _numbers(tail["exposure_us"], np.nan), _numbers(tail["trigger_seq"], -1),
                                _last_byte(batch, idx, dec.decoders[cls]))
            elif name == "health_t":
                cols, tail = _decode_with_tail(dec, batch, ch, idx, cls, ["channel", "extra_names", "extra_values"])
                health.add(cols["t_host_ns"], tail["channel"], tail["extra_names"], tail["extra_values"])
            elif name in camfit.COPIES_FRAME_HEADER and ch not in copies:
                copies[ch] = ctx.refits[ch] = camfit.CopiedFrameTimes(ch, cameras)
    ctx.pps = pps.finish() if have_pps else None
    pps_ok = ctx.pps if ctx.pps is not None and ctx.pps.ok else None
    for r in ctx.refits.values():
        if isinstance(r, timefit.DeviceClockRefit):
            r.finish(pps_ok)
    for r in cameras.values():
        r.finish(pps_ok, health)
    for r in copies.values():
        r.finish()
    return rd.report


def _decode_with_tail(dec, batch, ch, idx, cls, fields):
    """Header columns and the named tail fields of the events that decode."""
    cols, _ = dec.decode(batch, ch, idx, only=["header"])
    _, ok = dec.decoders[cls].decode_rows(batch, idx)
    return cols, dec.decoders[cls].decode_tail(batch, idx[ok], fields)


def _last_byte(batch, idx, tdec):
    """The int8 that ends each decodable event's data (image_t.time_source, after the pixels: read in place)."""
    _, ok = tdec.decode_rows(batch, idx)
    good = idx[ok]
    return batch.buf[batch.data_offsets[good] + batch.data_lens[good] - 1].view(np.int8)


def _numbers(vals, missing):
    """A tail column as a float64 array (a message whose tail did not decode gives missing)."""
    if isinstance(vals, np.ndarray):
        return vals.astype(np.float64)
    return np.array([missing if v is None else v for v in vals], np.float64)


# why a type keeps its online times (recorded in the manifest)
NO_REFIT_REASON = {
    "image_t": "re-fit not run (frames are re-fitted per clock mode of the camera: see the export's re-fit)",
    "tag_detections_t": "copies its frame's time (the CAMERA channel); re-fit not run",
    "camera_fix_t": "copies its frame's time (the CAMERA channel); re-fit not run",
    "pose_t": "stamped with the IMU sample it was propagated to",
    "innovation_t": "stamped with its measurement's time",
    "pps_t": "the edges are the host->GPS re-fit's input, not a device clock",
    "health_t": "a service's status, not a sample",
}


def export(log: str, out: str, formats: list[str], refit: bool = True, progress: bool = False,
           options: dict | None = None, channels: list[str] | None = None) -> dict:
    """Writes the log in every format asked into out/<format>/; returns the manifest dict. All or nothing: the
    formats and the manifest are written into a staging folder and moved into place together at the end."""
    outfiles.check_log(log)
    for f in formats:
        _writer_class(f)          # fail early on a bad name or a missing package
    ctx = ExportContext(log, out, dict(options or {}))
    index = logread.LogIndex()          # pass 2 replays where pass 1 found the events (no second parse)
    try:
        with outfiles.StagedOutput(out) as stage:
            return _export(log, stage, formats, refit, progress, channels, ctx, index)
    finally:
        index.close()


def _export(log, stage, formats, refit, progress, channels, ctx, index):
    outfiles.check_events(log, _pass_time_models(log, ctx, timefit.REFIT_TYPES, progress, index, refit))
    pps_ok = ctx.pps is not None and ctx.pps.ok
    ctx.base = "gps" if pps_ok or ctx.any_gps else "host"
    writers = [_writer_class(f)(stage.path(f), ctx) for f in formats]
    one_base = [f in ONE_TIME_BASE for f in formats]
    mapped = collections.Counter()
    unmapped = collections.Counter()
    mislabelled = collections.Counter()
    rd = logread.LogReader(log, progress=progress)
    dec = logread.ChannelDecoder()
    counts = collections.Counter()
    refitted = collections.Counter()
    want_images = any(getattr(w, "wants_images", False) for w in writers)
    for batch in rd.batches(index):
        for ch, idx in batch.channel_groups().items():
            if channels is not None and ch not in channels:
                continue
            cls = dec.type_of(batch, ch, idx)
            if cls is None:
                dec.undecodable[ch] += len(idx)
                continue
            cols, _ = dec.decode(batch, ch, idx, skip_tail=("data",))
            if cols is None or len(cols["log_t_us"]) == 0:
                continue
            name = cls.__name__
            ctx.channel_types[ch] = name
            cols = _with_times(cols, ctx.refits.get(ch), ctx.pps if pps_ok and ctx.base == "gps" else None)
            counts[ch] += len(cols["t_ns"])
            refitted[ch] += int(np.count_nonzero(cols["t_refit"])) if "t_refit" in cols else 0
            mapped[ch] += int(np.count_nonzero(cols["t_free_mapped"]))
            on_host = (cols["sync"] == timefit.SYNC_FREE) | (cols["t_ns"] < HOST_BASE_BELOW_NS)
            mislabelled[ch] += int(np.count_nonzero((cols["sync"] != timefit.SYNC_FREE) &
                                                    (cols["t_ns_online"] < HOST_BASE_BELOW_NS)))
            off_base = on_host & ~cols["t_free_mapped"] if ctx.base == "gps" else None
            if off_base is not None and off_base.any():
                unmapped[ch] += int(off_base.sum())
            images = None
            if name == "image_t" and want_images:
                _, ok = dec.decoders[cls].decode_rows(batch, idx)
                images = dec.decoders[cls].decode_tail(batch, idx[ok], ["data"])["data"]
            sub = None
            for w, one in zip(writers, one_base):
                if one and off_base is not None and off_base.any():
                    if sub is None:
                        keep = ~off_base
                        sub = ({k: _rows(v, keep) for k, v in cols.items()}, None if images is None else
                               _rows(images, keep))
                    if len(sub[0]["t_ns"]):
                        w.write(ch, name, *sub)
                else:
                    w.write(ch, name, cols, images)
    ctx.report = rd.report
    outfiles.check_events(log, rd.report)
    manifest = {
        "log": os.path.abspath(log),
        "exported_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "formats": list(formats),
        "times": TIME_NOTE,
        "time_base": {
            "base": ctx.base,
            "free_mapped_by": ("the log's PPS edges, two-sided re-fit (host -> GPS), within its holdover of the "
                               "first and last edge") if pps_ok and ctx.base == "gps" else None,
            "free_samples_mapped": sum(mapped.values()),
            "free_samples_unmapped": sum(unmapped.values()),
            "unmapped_left_out_of": [f for f, one in zip(formats, one_base) if one] if unmapped else [],
            "why": ("every file of one time base: a FREE (host clock) sample the PPS mapping does not cover "
                    "is left out of the formats that index by time; parquet and csv keep it (sync 0, "
                    "t_free_mapped false)") if unmapped else None},
        "channels": {ch: {"type": ctx.channel_types[ch], "messages": counts[ch], "t_ns_refitted": refitted[ch],
                          "t_ns_online_only": counts[ch] - refitted[ch],
                          "t_free_mapped": mapped[ch], "t_free_unmapped": unmapped[ch],
                          "t_host_time_labelled_gps": mislabelled[ch],
                          "clock_refit": ctx.refits[ch].stats if ch in ctx.refits else
                          {"refit": False, "reason": NO_REFIT_REASON.get(ctx.channel_types[ch],
                                                                         "no device clock model for this type")}}
                     for ch in counts},
        "pps_refit": ctx.pps.stats if ctx.pps is not None else None,
        "reader": rd.report.as_dict(),
        "undecodable": dict(dec.undecodable),
    }
    for w in writers:
        w.close(manifest)
    with open(stage.path("rigsync_export.json"), "w") as f:
        json.dump(manifest, f, indent=2)
    stage.commit()
    return manifest


def _rows(v, keep):
    """The rows of a column (numpy array or list) where keep is true."""
    if isinstance(v, np.ndarray):
        return v[keep]
    return [x for x, k in zip(v, keep) if k]


def _with_times(cols, refit, pps=None):
    """Columns with t_ns first (best), then t_ns_online, t_refit and t_free_mapped. pps: a fitted PpsRefit that
    maps the FREE samples (host clock, online or re-fitted) onto GPS, or None."""
    online = cols["t_ns"]
    if refit is not None and refit.ready:
        best, done = refit.apply(cols["t_dev"], cols["t_host_ns"], online, cols["sync"])
    else:
        best, done = online, np.zeros(len(online), bool)
    free_mapped = np.zeros(len(online), bool)
    if pps is not None:
        # FREE, or stamped LOCKED/HOLDOVER with a time that can only be the host clock's (before 1983 as GPS
        # time: a service that copied a FREE measurement's time but not its sync)
        free = (cols["sync"] == timefit.SYNC_FREE) | (best < HOST_BASE_BELOW_NS)
        if free.any():
            g, inside = pps.to_gps(best[free])
            best = best.copy()
            best[free] = np.where(inside, g, best[free])
            free_mapped[free] = inside
    out = collections.OrderedDict()
    out["t_ns"] = best
    out["t_ns_online"] = online
    out["t_refit"] = done
    out["t_free_mapped"] = free_mapped
    for k, v in cols.items():
        if k != "t_ns":
            out[k] = v
    return out
