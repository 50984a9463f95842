"""`rigsync calibrate imu|cam-imu|latency LOG`: IMU multi-position calibration, camera-IMU rotation/time offset, the
IMU's delivery latency against the INS."""
from __future__ import annotations

import argparse
import os
import sys

import yaml


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("calibrate",
                              help="calibrate the IMU (multi-position), camera-IMU rotation/time, the IMU's latency",
                              description="Calibrations from a rigsync log.")
    sub = p.add_subparsers(dest="what", metavar="WHAT")
    pi = sub.add_parser("imu", help="accel bias, scale, misalignment and gyro bias from static poses",
                        description="Accelerometer bias, scale factor and misalignment, and gyro bias, from "
                                    "static poses spread over the sphere (found automatically): the calibrated "
                                    "specific force must have the local gravity's magnitude in every pose.")
    pi.add_argument("log", help="rigsync LCM log with the static poses")
    pi.add_argument("-o", "--out", help="result YAML (default LOG.imu_calib.yaml)")
    pi.add_argument("--channel", default="IMU", help="IMU channel, imu_t")
    pi.add_argument("--gravity", type=float, help="local gravity magnitude, m/s^2 (default: normal gravity at "
                                                  "--lat/--height, else 9.80665)")
    pi.add_argument("--lat", type=float, help="site latitude, deg (normal gravity; vertical Earth rate removed "
                                              "from the gyro bias; default: none, standard gravity)")
    pi.add_argument("--height", type=float, default=0.0, help="site height, m")
    pi.add_argument("--window-s", type=float, default=1.0, help="static detector window, s")
    pi.add_argument("--min-static-s", type=float, default=3.0, help="shortest static pose kept, s")
    pi.set_defaults(func=run_imu)
    pc = sub.add_parser("cam-imu", help="camera-to-IMU rotation, gyro bias/scale and time offset",
                        description="Matches the rotation between consecutive camera poses (from a tag seen "
                                    "by the camera) with the integrated gyro in a Levenberg-Marquardt fit of "
                                    "the camera-to-IMU rotation, gyro bias and scale, and the time offset "
                                    "(t_imu = t_cam + t_offset). Also writes Kalibr's camchain-imucam YAML.")
    pc.add_argument("log", help="rigsync LCM log with IMU and tag detections of a rotating rig")
    pc.add_argument("-o", "--out", help="result YAML (default LOG.cam_imu.yaml; Kalibr layout beside it)")
    pc.add_argument("--imu-channel", default="IMU", help="IMU channel, imu_t")
    pc.add_argument("--tags-channel", default="TAGS", help="tag detections channel, tag_detections_t")
    pc.add_argument("--tag-id", type=int, help="tag to use (default: the one seen most)")
    pc.add_argument("--max-offset-ms", type=float, default=50.0, help="search range of the time offset, ms")
    pc.add_argument("--rig", help="the estimator's rig YAML: camera intrinsics, distortion and resolution for "
                                  "the Kalibr camchain (default: rig.yaml beside the log, if there is one)")
    pc.add_argument("--camera-yaml", help="camera intrinsics/distortion/resolution YAML (EuRoC keys), instead "
                                          "of --rig (default: none)")
    pc.add_argument("--image-channel", help="image channel whose bag topic /rigsync/<channel> the camchain names "
                                            "(default: the log's image channel)")
    pc.set_defaults(func=run_cam_imu)
    pl = sub.add_parser("latency", help="the IMU's delivery latency against the INS on GPS time",
                        description="The delivery floor of the IMU's serial path (which passive sync cannot see) "
                                    "from a log of the rig being rocked or turned: the INS's rotation rates (on GPS "
                                    "time) against the IMU's, cross-correlated. Prints the latency with its "
                                    "1-sigma, writes them to OUT (YAML) and, with --write-config, as the "
                                    "service's --latency-us/--latency-sigma-us (RIGSYNC_DMU11_LATENCY in "
                                    "/etc/default/rigsync). Needs rotation with angular acceleration on the axes "
                                    "(rock the rig by hand for 30-60 s; a steady turn or a still rig gives nothing).")
    pl.add_argument("log", help="rigsync LCM log with IMU and INS of a rig rocked by hand")
    pl.add_argument("-o", "--out", help="result YAML (default LOG.latency.yaml)")
    pl.add_argument("--imu-channel", default="IMU", help="IMU channel, imu_t")
    pl.add_argument("--ins-channel", default="INS", help="INS channel, ins_t")
    pl.add_argument("--max-lag-ms", type=float, default=50.0, help="search range of the latency, ms (default 50)")
    pl.add_argument("--write-config", metavar="ENVFILE",
                    help="set RIGSYNC_DMU11_LATENCY in this environment file (the appliance's /etc/default/rigsync; "
                         "default: none)")
    pl.set_defaults(func=run_latency)
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])
    return p


def _default_out(log, suffix):
    return log + suffix


def run_imu(args: argparse.Namespace) -> int:
    from ..calib import imu
    t, g, a = imu.read_imu(args.log, args.channel)
    grav = args.gravity
    if grav is None:
        grav = imu.normal_gravity_m_s2(args.lat, args.height) if args.lat is not None else imu.G_STANDARD_M_S2
    res = imu.calibrate(t, g, a, gravity_m_s2=grav, lat_deg=args.lat, window_s=args.window_s,
                        min_s=args.min_static_s)
    out = args.out or _default_out(args.log, ".imu_calib.yaml")
    with open(out, "w") as f:
        f.write("# rigsync calibrate imu: accelerometer model and gyro bias from static poses\n")
        yaml.safe_dump(res, f, sort_keys=False)
    print(f"{res['poses']} static poses, residual {res['residual_rms_m_s2'] * 1e3 / imu.G_STANDARD_M_S2:.4f} mg rms")
    print("accel bias mg:      " + " ".join(f"{v:9.4f}" for v in res["accel_bias_mg"]))
    print("accel scale ppm:    " + " ".join(f"{v:9.1f}" for v in res["accel_scale_ppm"]))
    print("misalignment deg:   " + " ".join(f"{k}={v:.4f}" for k, v in res["accel_misalignment_deg"].items()))
    print("gyro bias deg/h:    " + " ".join(f"{v:9.3f}" for v in res["gyro_bias_deg_h"]))
    print(f"wrote {out}")
    return 0


def run_cam_imu(args: argparse.Namespace) -> int:
    from ..calib import camimu
    res = camimu.calibrate_log(args.log, imu_channel=args.imu_channel, tags_channel=args.tags_channel,
                               tag_id=args.tag_id, max_offset_s=args.max_offset_ms / 1e3)
    out = args.out or _default_out(args.log, ".cam_imu.yaml")
    with open(out, "w") as f:
        f.write("# rigsync calibrate cam-imu: t_imu = t_cam + t_offset_s; R_cam_from_imu maps IMU-frame vectors "
                "into the camera frame\n")
        yaml.safe_dump(res, f, sort_keys=False)
    kal = os.path.splitext(out)[0] + ".kalibr-camchain-imucam.yaml"
    print(f"R_cam_from_imu (deg, rotation vector): {res['rotvec_cam_from_imu_deg']}")
    print(f"time offset t_imu - t_cam: {res['t_offset_s'] * 1e3:.4f} ms")
    print(f"gyro bias rad/s: {res['gyro_bias_rad_s']}, scale ppm: {res['gyro_scale_ppm']}")
    import numpy as np
    lev = res.get("lever_arm") or {}
    if lev.get("solved"):
        print(f"lever arm p_cam_in_imu (m): {np.round(lev['p_cam_in_imu_m'], 4).tolist()} +- "
              f"{np.round(lev['sigma_m'], 4).tolist()} (1 sigma; gravity {lev['gravity_m_s2']:.3f} m/s^2)")
    else:
        print(f"warning: lever arm not solved: {lev.get('note')}", file=sys.stderr)
    try:
        camera, channel = _camera_for_kalibr(args)
        layout = camimu.kalibr_layout(res, camera, "/rigsync/" + channel)
    except ValueError as e:
        print(f"wrote {out}; Kalibr camchain not written: {e}", file=sys.stderr)
        return 0
    with open(kal, "w") as f:
        yaml.safe_dump(layout, f, sort_keys=False, default_flow_style=None)
    print(f"wrote {out} and {kal} (rostopic /rigsync/{channel}, as `rigsync export -f rosbag2` names it)")
    return 0


def _camera_for_kalibr(args):
    """(EuRoC-style camera entries, image channel) from --rig / --camera-yaml / rig.yaml beside the log and the
    log's image frames (their resolution wins over the file's)."""
    from .. import logread
    from ..export.traj import camera_from_rig
    camera = {}
    rig = args.rig
    if rig is None and args.camera_yaml is None:
        beside = os.path.join(os.path.dirname(os.path.abspath(args.log)), "rig.yaml")
        rig = beside if os.path.exists(beside) else None
    if rig:
        camera.update(camera_from_rig(rig))
    if args.camera_yaml:
        with open(args.camera_yaml) as f:
            camera.update(yaml.safe_load(f) or {})
    channel, size = args.image_channel, None
    rd = logread.LogReader(args.log)
    dec = logread.ChannelDecoder(tail=False)
    for batch in rd.batches():
        for ch, idx in batch.channel_groups().items():
            cls = dec.type_of(batch, ch, idx)
            if cls is None or cls.__name__ != "image_t" or (channel is not None and ch != channel):
                continue
            cols, _ = dec.decode(batch, ch, idx)
            if cols is not None and len(cols["width"]):
                channel, size = ch, [int(cols["width"][0]), int(cols["height"][0])]
                break
        if size is not None:
            break
    if size is not None:
        camera["resolution"] = size
    if channel is None:
        raise ValueError("the log has no image channel to name as the camchain's rostopic: give --image-channel")
    return camera, channel


def run_latency(args: argparse.Namespace) -> int:
    from ..calib import latency
    res = latency.calibrate_log(args.log, args.imu_channel, args.ins_channel, args.max_lag_ms / 1e3)
    out = args.out or _default_out(args.log, ".latency.yaml")
    with open(out + ".tmp", "w") as f:
        f.write("# rigsync calibrate latency: the IMU's t_ns are latency_us late against the INS on GPS time; the "
                "service takes service_latency_us off (--latency-us) and states service_latency_sigma_us\n")
        yaml.safe_dump(res, f, sort_keys=False)
    os.replace(out + ".tmp", out)
    print(f"IMU latency against the INS: {res['latency_us']:+.1f} us +- {res['sigma_us']:.1f} us (1 sigma; formal "
          f"{res['sigma_formal_us']:.1f}, over {res['segments']} segments {res['sigma_segments_us']:.1f}); "
          f"rms angular acceleration {res['ang_accel_rms_rad_s2']:.2f} rad/s^2, {res['ins_samples']} INS rates")
    if not res["absolute"]:
        print(f"warning: only {100 * res['ins_own_time_fraction']:.0f} % of the INS outputs carry the INS's own GPS "
              f"time (PPS and UTC on the INS): the others were stamped by rigsync on arrival, so their own serial "
              f"floor is in the reference and the latency is the IMU's minus the INS's; connect the INS's PPS and "
              f"UTC for an absolute one", file=sys.stderr)
    print(f"the log's service already took off {res['log_latency_us']:.1f} us: run it with --latency-us "
          f"{res['service_latency_us']:.1f} --latency-sigma-us {res['service_latency_sigma_us']:.1f}")
    if args.write_config:
        line = latency.write_config(args.write_config, res)
        print(f"wrote {line} to {args.write_config} (restart rigsync-dmu11 to use it)")
    print(f"wrote {out}")
    return 0
