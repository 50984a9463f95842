"""`rigsync overlay LOG --assets ASSETS.yaml -o OUT`: the AR label overlay drawn into every camera frame."""
from __future__ import annotations

import argparse
import os


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("overlay", help="draw plant assets into the camera frames with the fused pose (AR labels)",
                       description="Projects each asset (id, label, site-frame position) into each camera frame "
                                   "with the fused POSE at the frame's instant and the rig's camera model "
                                   "(distortion included): labelled markers, arrows at the border for assets out "
                                   "of view, labels drawn as unreliable (orange, '?') when POSE says so. Writes "
                                   "OUT/frames/*.png, OUT/overlay.mp4, OUT/contact_sheet.png and OUT/overlay.csv.")
    p.add_argument("log", help="LCM log with a camera (image_t) channel and the fused POSE (pose_t)")
    p.add_argument("--assets", required=True,
                   help="YAML: assets: [{id: V-101, label: inlet valve, p_site_m: [x, y, z]}, ...]")
    p.add_argument("-o", "--out", required=True, help="output folder")
    p.add_argument("--rig", help="rig YAML (camera intrinsics, distortion, mounting; default: rig.yaml beside "
                                 "the log)")
    p.add_argument("--camera-channel", help="image channel (default: CAMERA, else the log's first image_t channel)")
    p.add_argument("--pose-channel", default="POSE", help="fused pose channel")
    p.add_argument("--every", type=int, default=1, help="draw every Nth frame")
    p.add_argument("--no-video", action="store_true", help="no MP4")
    p.add_argument("--fps", type=float, default=0.0, help="MP4 frame rate (0: the camera's)")
    p.add_argument("--video-scale", type=float, default=0.5, help="MP4 frames scaled by this")
    p.add_argument("--sheet", type=int, default=12, help="frames on the contact sheet (0: none)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import overlay
    rig = args.rig
    if rig is None:
        beside = os.path.join(os.path.dirname(os.path.abspath(args.log)), "rig.yaml")
        if not os.path.exists(beside):
            raise ValueError(f"no --rig given and no rig.yaml beside {args.log}: the camera model comes from it")
        rig = beside
    if args.every < 1 or args.video_scale <= 0:
        raise ValueError("--every must be >= 1 and --video-scale > 0")
    r = overlay.run(args.log, args.assets, rig, args.out, args.camera_channel, args.pose_channel, args.every,
                    not args.no_video, args.fps, args.sheet, args.video_scale, progress=not args.quiet)
    print(f"{r['frames']} frames of {r['camera_channel']} -> {args.out}/frames"
          + (f", {r['video']}" if r["video"] else "") + (f", {r['contact_sheet']}" if r["contact_sheet"] else "")
          + f", {r['csv']}")
    return 0
