"""The simulated rig's sensors, in one registry: each entry starts its simulator and the real service it feeds.

Adding a sensor to the simulator is one entry here (and its simulator module): `rigsync sim --sensors`, its help,
the rig's start order, the serial-port set-up and the services that run SCHED_FIFO all come from SENSORS.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from .. import paths

if TYPE_CHECKING:
    from .rig import Rig


@dataclass(frozen=True)
class Sensor:
    """One simulated sensor and the service it drives."""
    name: str                   # its name in --sensors
    what: str                   # what it simulates, for --help
    service: str                # the rigsync service the simulator feeds
    start: Callable[[Rig, int, float], None]   # (rig, t_start_ns of the sensors, duration_s): simulator + service
    serial: bool = False        # talks over a pty (the serial services' PM QoS request and latency calibration)
    realtime: bool = True       # its service runs SCHED_FIFO, as the appliance's unit asks
    default: bool = True        # part of `rigsync sim` without --sensors
    needs_netns: bool = False   # only inside a private network namespace (GigE Vision discovery broadcasts)
    prepare: Callable[[Rig], None] | None = None   # once the time base runs, before the other sensors start
    time_base: bool = False     # starts first, before any sensor is prepared (the others lock on it)


def _start_pps(rig: Rig, t_start_ns: int, duration_s: float) -> None:
    """The time base first: PPS edges start pps_lead_s early so every sensor can lock on them."""
    fifo = os.path.join(rig.out, "pps.fifo")
    link = os.path.join(rig.out, "gnss")
    rig.truth["PPS"] = os.path.join(rig.out, "pps-truth.json")
    rig.sim_and_service(
        ("sim-pps", [sys.executable, "-m", "rigsync.sim.pps", "--fifo", fifo, "--link", link,
                     "--truth", rig.truth["PPS"], "--duration", str(duration_s + rig.pps_lead_s + 3),
                     "--seed", str(rig.seed), "--start-ns", str(t_start_ns - int(rig.pps_lead_s * 1e9))], False),
        ("rigsync-pps", [paths.service("rigsync-pps"), "--edge", "fifo:" + fifo, "--nmea", link, "--lcm", rig.url],
         True), link)


def _start_dmu11(rig: Rig, t_start_ns: int, duration_s: float) -> None:
    link = os.path.join(rig.out, "dmu11")
    rig.truth["IMU"] = os.path.join(rig.out, "dmu11-truth.csv")
    attitude = []
    if rig.motion_obj is not None:
        attitude = rig.motion_args() + ["--lat", str(rig.origin[0])]
    elif rig.scene_truth:
        attitude = ["--attitude", ",".join(repr(float(v)) for v in rig.scene_truth["q_site_from_body"]),
                    "--lat", str(rig.origin[0])]
    rig.sim_and_service(
        ("sim-dmu11", [sys.executable, "-m", "rigsync.sim.dmu11", "--link", link, "--truth", rig.truth["IMU"],
                       "--duration", str(duration_s), "--drift-ppm", str(rig.drift_ppm), "--seed", str(rig.seed),
                       "--start-ns", str(t_start_ns)] + (["--realtime"] if rig.realtime else []) + attitude, False),
        ("rigsync-dmu11", [paths.service("rigsync-dmu11"), "--port", link, "--lcm", rig.url,
                           "--latency-us", f"{rig.latency_us:.1f}", *rig.serial_opts], True), link)


def _start_rovins(rig: Rig, t_start_ns: int, duration_s: float) -> None:
    from . import rovins
    moving = rig.motion_obj is not None
    sim, svc, link, truth = rovins.rig_commands(rig.out, duration_s, t_start_ns, paths.service("rigsync-rovins"),
                                                rig.url, seed=rig.seed, motion=rig.motion if moving else "circle",
                                                motion_duration_s=duration_s if moving else None,
                                                rig_yaml=rig.rig_yaml if moving else None)
    rig.truth["INS"] = truth
    rig.sim_and_service(sim, (svc[0], svc[1] + rig.serial_opts, svc[2]), link)


def _start_camera(rig: Rig, t_start_ns: int, duration_s: float) -> None:
    """The fake GigE camera serving the scene, the tag front-end and the estimator, then rigsync-camera."""
    import time

    from . import camera as simcam
    rig.truth["CAMERA"] = os.path.join(rig.out, "camera-truth.csv")
    triggered = "TRIGGER" in rig.truth
    fake = simcam.fake_camera_cmd(serial="DEMO", scene=rig.scene_pgm, truth=rig.truth["CAMERA"], latch=True)
    if triggered:
        # the camera's Line0 on the sync board's trigger output: one exposure per trigger; one trigger is missed,
        # a glitch on the line exposes a frame no trigger reported, one frame is lost in transport
        fake += ["--trigger-times", rig.truth["TRIGGER"], "--skip-trigger", str(TRIGGER_SKIPPED_SEQ),
                 "--spurious-after", str(TRIGGER_SPURIOUS_AFTER), "--drop-frame", str(TRIGGER_DROPPED_FRAME)]
    if rig.motion_obj is not None:
        # each frame a view from the camera's pose at its mid-exposure, rendered ahead (rigsync.sim.scenecam)
        views = os.path.join(rig.out, "views.txt")
        open(views, "w").close()
        fake += ["--scene-list", views]
        rig.sims.append(rig.start_process("sim-views", [
            sys.executable, "-m", "rigsync.sim.scenecam", "--dir", _views_dir(rig), "--list", views,
            "--start-ns", str(t_start_ns), "--fps", str(rig.camera_fps), "--duration", str(duration_s + 5.0),
            "--camera-truth", rig.truth["CAMERA"],
            *rig.motion_args()]))
    rig.sims.append(rig.start_process("sim-camera", fake))
    time.sleep(0.5)
    # the tags' regions at full resolution, threads and the search's decimation chosen by rigsync-tags from the
    # frame size and the cores (estimator/tags/README.md); rig.tags_args adds to that (the bench's baseline)
    rig.start_process("rigsync-tags", [paths.service("rigsync-tags"), "--rig", rig.rig_yaml, "--lcm", rig.url,
                                       *getattr(rig, "tags_args", [])])
    tuning = ["--config", _moving_rig_tuning(rig)] if rig.motion_obj is not None else []
    rig.start_process("rigsync-estimator", [paths.service("rigsync-estimator"), "--rig", rig.rig_yaml,
                                            "--lcm", rig.url, *tuning])
    rig.start_process("rigsync-camera", [paths.service("rigsync-camera"), "--camera", "Aravis-Fake-DEMO",
                                         "--lcm", rig.url, "--packet-size", str(CAMERA_PACKET_SIZE)] +
                      (["--trigger", "Line0", "--exposure-us", str(TRIGGER_EXPOSURE_US)] if triggered
                       else ["--fps", str(rig.camera_fps)]))


def _views_dir(rig: Rig) -> str:
    """Where the renderer writes the camera's views (5 MB each, deleted once served): memory (/dev/shm) when there
    is one, so that they add nothing to the disk the logger writes to; else the run's folder."""
    shm = "/dev/shm"
    if os.path.isdir(shm) and os.access(shm, os.W_OK):
        return os.path.join(shm, f"rigsync-views-{os.getpid()}-{os.path.basename(rig.out)}")
    return os.path.join(rig.out, "views")


def _moving_rig_tuning(rig: Rig) -> str:
    """The estimator's tuning for the moving rig, in the run's folder: fixes accepted up to 2 s late (the detector
    takes 0.3-1 s a full frame on the loaded 2 cores; the estimator's default keeps 0.5 s of history). The trolley's
    constraints come with the rig file's platform: trolley."""
    import yaml
    tuning = {"camera": {"max_latency_s": 2.0}}
    path = os.path.join(rig.out, "tuning.yaml")
    with open(path, "w") as f:
        f.write("# rigsync sim: the estimator's tuning for this run\n" + yaml.safe_dump(tuning, sort_keys=False))
    return path


#: GVSP packet size of the simulated rig's camera, bytes: a jumbo packet, what rigsync-camera negotiates with a GigE
#: camera on a jumbo-frame link (MTU 9000). Our fake cannot fire GigE Vision test packets, so the negotiation would
#: leave it at the fake's 1400 B default: 6 times the packets, which cost the fake (sending) and rigsync-camera
#: (receiving) 3 and 2.5 times the CPU a 5 MB frame (measured: 15 vs 5 ms, 9 vs 3.6 ms)
CAMERA_PACKET_SIZE = 8192
TRIGGER_EXPOSURE_US = 2000   # the camera's exposure when the sync board triggers it (mid-exposure on the grid)
TRIGGER_SKIPPED_SEQ = 20     # the board's trigger the simulated camera misses (a trigger without frame)
TRIGGER_SPURIOUS_AFTER = 25  # 300 ms after this trigger a glitch on the camera's line (a frame without trigger)
TRIGGER_DROPPED_FRAME = 30   # the simulated camera's frame (counter) lost in transport (a trigger without frame)


def _start_trigger(rig: Rig, t_start_ns: int, duration_s: float) -> None:
    """The sync board: its firmware core on the rig's GPS time behind a pty, then rigsync-trigger."""
    from . import trigger
    if "PPS" not in rig.truth:
        raise RuntimeError("--sensors ...,trigger needs pps: the sync board locks to the rig's PPS")
    # with the camera the board triggers it at its frame rate (a whole number dividing the second)
    rate = int(rig.camera_fps) if "camera" in rig.sensors else 10
    sim, svc, link, truth = trigger.rig_commands(rig.out, rig.truth["PPS"], rig.url, rate_hz=max(rate, 1),
                                                 exposure_us=TRIGGER_EXPOSURE_US, seed=rig.seed)
    rig.truth["TRIGGER"] = truth
    rig.sim_and_service(sim, svc, link)


def _prepare_camera(rig: Rig) -> None:
    rig.prepare_scene()


# in start order: the time base first, the camera last (its scene is prepared before the IMU starts: the IMU's
# attitude follows it)
SENSORS: tuple[Sensor, ...] = (
    Sensor("pps", "GNSS receiver: PPS edges and NMEA", "rigsync-pps", _start_pps, time_base=True),
    Sensor("dmu11", "DMU-11 IMU on a serial port", "rigsync-dmu11", _start_dmu11, serial=True),
    Sensor("rovins", "Rovins FOG INS on a serial port", "rigsync-rovins", _start_rovins, serial=True),
    Sensor("trigger", "sync board (its firmware core) triggering on the PPS grid, on a serial port", "rigsync-trigger",
           _start_trigger, serial=True, default=False),
    Sensor("camera", "Manta GigE camera (fake, with tag scenes; brings rigsync-tags and the estimator)",
           "rigsync-camera", _start_camera, needs_netns=True, prepare=_prepare_camera),
)


def names() -> tuple[str, ...]:
    return tuple(s.name for s in SENSORS)


def defaults() -> tuple[str, ...]:
    return tuple(s.name for s in SENSORS if s.default)


def get(name: str) -> Sensor:
    for s in SENSORS:
        if s.name == name:
            return s
    raise ValueError(f"unknown sensor {name!r} (known: {', '.join(names())})")


def parse(text: str, option: str = "--sensors") -> tuple[str, ...]:
    """Comma-separated sensor names -> names in start order; a ValueError names the unknown ones."""
    asked = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [s for s in asked if s not in names()]
    if unknown:
        raise ValueError(f"{option}: unknown sensor(s) {', '.join(unknown)} ({', '.join(names())})")
    return ordered(asked)


def ordered(asked: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The asked names in the registry's start order (each once)."""
    return tuple(s.name for s in SENSORS if s.name in asked)


def realtime_services() -> tuple[str, ...]:
    return tuple(s.service for s in SENSORS if s.realtime)
