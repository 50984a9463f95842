"""One motion for the whole simulated rig: the rig body's trajectory, its mounting, the tag boards and the outages.

Every simulator of `rigsync sim` builds the same RigMotion from (preset, duration, seed) and reads its own sensor's
view of it: the DMU-11 its delta-angles and delta-velocities, the INS its navigation at its mounting point (with
small INS errors), the camera its pose at each frame's mid-exposure, the truth publisher the body state itself.

Frames: site = ENU at the rig file's site.origin; body = the IMU's axes (x forward, y left, z up), its origin the
IMU's (the estimator's body, so TRUTH compares with POSE directly). The rig file carries the mounting: the camera in
`camera.q_body_from_cam` / `camera.p_cam_in_body_m`, the INS in a top-level `ins:` section (`q_body_from_ins`,
`p_ins_in_body_m`: the INS's own axes, x forward, y port, z up, and its reference point in the body frame).

Presets: `trolley` (the study's third collection: a trolley pushed round an 8 m circle about a crate stack with four
tag boards, with stops) and `walk` (the same site, hand-held: faster, with step bob, sway and glances away). The
motion time t_s is seconds from the sensors' common start (the rig's t_start_ns on CLOCK_MONOTONIC).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .trajectory import _cumtrapz, _dsmoothstep, _smoothstep, body_rate_zyx, rot_zyx

FINE_HZ = 1000.0
PRESETS = ("trolley", "walk")

# the mounting of the simulated rig (the rig file written for the run carries it): the camera on a mast looking
# left (toward the circle's centre while the rig goes round counter-clockwise), the INS behind the IMU
R_BODY_FROM_CAM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])   # cam z = body y, cam y = -body z
P_CAM_IN_BODY_M = np.array([0.10, 0.15, 0.35])
R_BODY_FROM_INS = np.eye(3)
P_INS_IN_BODY_M = np.array([-0.20, 0.0, 0.05])

# the INS's own errors (1 sigma, first-order Gauss-Markov): within what it states in its telegrams (0.02 m
# horizontal, 0.05 m vertical, heading 0.05 deg, roll/pitch 0.01 deg, velocity 0.01 m/s)
INS_POS_SIGMA_M = (0.008, 0.008, 0.015)
INS_ATT_SIGMA_DEG = (0.004, 0.004, 0.02)      # roll, pitch, heading
INS_VEL_SIGMA_M_S = 0.003
INS_ERR_TAU_S = 20.0


@dataclass
class Preset:
    radius_m: float
    speed_m_s: float
    height_m: float
    still_s: float                      # standing still at the start (the estimator's still window)
    stops: tuple                        # (start_s, length_s) of each stop after the start
    outages: tuple                      # (start_s, length_s): the boards out of the camera's view
    hand_held: bool = False
    ramp_s: float = 2.0


def preset(name: str, duration_s: float) -> Preset:
    """The preset's timeline scaled to the run: stops and outages at fixed fractions of the moving time."""
    if name not in PRESETS:
        raise ValueError(f"unknown motion {name!r} (known: {', '.join(PRESETS)})")
    still = 5.0
    moving = max(duration_s - still, 1.0)
    at = lambda f: still + f * moving
    if name == "trolley":
        # two stops of 3 s; two outages while moving (the boards hidden behind the crates): 5 s, which the trolley
        # rides out within the tolerance, and 12 s, after which its predicted error has grown past it
        return Preset(4.0, 0.6, 1.0, still, ((at(0.30), 3.0), (at(0.85), 3.0)),
                      ((at(0.42), 5.0), (at(0.58), 12.0)) if duration_s >= 45 else ((at(0.5), 3.0),))
    return Preset(3.5, 1.3, 1.4, still, ((at(0.55), 2.0),),
                  ((at(0.35), 4.0), (at(0.8), 3.0)) if duration_s >= 30 else ((at(0.5), 3.0),), hand_held=True,
                  ramp_s=1.5)


def _speed_profile(t, pr: Preset):
    """k(t) in [0, 1] and dk/dt: 0 still, a smooth start, smooth stops."""
    r = pr.ramp_s
    k = _smoothstep((t - pr.still_s) / r)
    dk = _dsmoothstep((t - pr.still_s) / r) / r
    for a, n in pr.stops:
        b = a + max(n, 0.0) + r
        k = k - (_smoothstep((t - a) / r) - _smoothstep((t - b) / r))
        dk = dk - (_dsmoothstep((t - a) / r) - _dsmoothstep((t - b) / r)) / r
    return k, dk


@dataclass
class Boards:
    """Four boards of 2 x 2 tags on the faces of the central crate stack, facing out."""
    tags: list = field(default_factory=list)


def boards(half_width_m: float = 0.6, height_m: float = 1.25, size_m: float = 0.16, spacing_m: float = 0.25) -> list:
    from . import tagscene as ts
    tags = []
    k = 0
    for face in range(4):
        a = face * math.pi / 2
        n = np.array([math.cos(a), math.sin(a), 0.0])          # the face's outward normal
        side = np.array([-math.sin(a), math.cos(a), 0.0])
        c = n * half_width_m + np.array([0.0, 0.0, height_m])
        for r in (-0.5, 0.5):
            for s in (-0.5, 0.5):
                p = c + side * s * spacing_m + np.array([0.0, 0.0, -r * spacing_m])
                tags.append(ts.Tag(k, size_m, p, ts.facing(p, p + n)))
                k += 1
    return tags


class RigMotion:
    """The rig body's motion on a fine grid (1 kHz) over [0, duration_s + margin], and its sensors' views."""

    def __init__(self, name: str = "trolley", duration_s: float = 60.0, seed: int = 0, margin_s: float = 15.0) -> None:
        self.name = name
        self.duration_s = duration_s
        self.seed = seed
        self.preset = pr = preset(name, duration_s)
        rng = np.random.default_rng([seed, 21])
        t = np.arange(int(round((duration_s + margin_s) * FINE_HZ)) + 1) / FINE_HZ
        k, dk = _speed_profile(t, pr)
        s, ds = pr.speed_m_s * k, pr.speed_m_s * dk
        R = pr.radius_m
        theta0 = -math.pi / 2 + rng.uniform(-0.3, 0.3)
        theta = theta0 + _cumtrapz(s / R, 1.0 / FINE_HZ)
        dtheta = s / R
        n = len(t)
        p, v, a = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        ct, st = np.cos(theta), np.sin(theta)
        p[:, 0], p[:, 1], p[:, 2] = R * ct, R * st, pr.height_m
        v[:, 0], v[:, 1] = -s * st, s * ct
        a[:, 0] = -ds * st - s * dtheta * ct
        a[:, 1] = ds * ct - s * dtheta * st
        yaw = theta + math.pi / 2
        dyaw = dtheta.copy()
        if pr.hand_held:
            w = 2 * math.pi * 1.8                                # steps
            bob = 0.02
            ddk = np.gradient(dk, 1.0 / FINE_HZ)
            p[:, 2] += bob * k * np.sin(w * t)
            v[:, 2] = bob * (dk * np.sin(w * t) + k * w * np.cos(w * t))
            a[:, 2] = bob * (ddk * np.sin(w * t) + 2 * dk * w * np.cos(w * t) - k * w * w * np.sin(w * t))
            amp_p, amp_r, fp, fr = math.radians(1.5), math.radians(1.5), w, 0.5 * w
            # glances: the body yaw turns away and back now and then (sin^2 bumps)
            for st_s, ang, dur in ((pr.still_s + 4.0, math.radians(12), 2.0),
                                   (pr.still_s + 0.6 * (duration_s - pr.still_s), math.radians(-10), 2.0)):
                x = (t - st_s) / dur
                inside = (x > 0) & (x < 1)
                yaw = yaw + np.where(inside, ang * np.sin(np.pi * x) ** 2, 0.0)
                dyaw = dyaw + np.where(inside, ang * np.pi / dur * np.sin(2 * np.pi * x), 0.0)
        else:
            amp_p, amp_r = math.radians(0.2), math.radians(0.2)  # floor vibration
            fp, fr = 2 * math.pi * rng.uniform(3.0, 5.0, 2)
        ph = rng.uniform(0, 2 * math.pi, 2)
        pitch = amp_p * k * np.sin(fp * t + ph[0])
        dpitch = amp_p * (dk * np.sin(fp * t + ph[0]) + k * fp * np.cos(fp * t + ph[0]))
        roll = amp_r * k * np.sin(fr * t + ph[1])
        droll = amp_r * (dk * np.sin(fr * t + ph[1]) + k * fr * np.cos(fr * t + ph[1]))
        self.t_s = t
        self.p_m, self.v_m_s, self.a_m_s2 = p, v, a
        self.euler = np.stack([yaw, pitch, roll], 1)
        self.w_body_rad_s = body_rate_zyx(yaw, pitch, roll, dyaw, dpitch, droll)
        self.moving = k > 1e-6
        self._tags = self._camera = None
        self.outages = tuple((a0, a0 + n0) for a0, n0 in pr.outages)
        self.R_body_from_cam, self.p_cam_in_body_m = R_BODY_FROM_CAM, P_CAM_IN_BODY_M
        self.R_body_from_ins, self.p_ins_in_body_m = R_BODY_FROM_INS, P_INS_IN_BODY_M

    # the tag boards and the camera (tagscene, which brings OpenCV: only the processes that need them load it)
    @property
    def tags(self) -> list:
        if self._tags is None:
            self._tags = boards()
        return self._tags

    @property
    def camera(self):  # noqa: ANN201 (tagscene.Camera, imported lazily)
        if self._camera is None:
            from . import tagscene as ts
            self._camera = ts.Camera()
        return self._camera

    @camera.setter
    def camera(self, c) -> None:
        self._camera = c

    # ------------------------------------------------------------ the body

    def _interp(self, x, t_s):
        t = np.clip(np.asarray(t_s, float), 0.0, self.t_s[-1])
        if x.ndim == 1:
            return np.interp(t, self.t_s, x)
        return np.stack([np.interp(t, self.t_s, x[:, i]) for i in range(x.shape[1])], -1)

    def state(self, t_s) -> dict:
        """The body at motion times t_s (s, array): p, v, a (site, m, m/s, m/s^2), R_site_from_body, w_body (rad/s)."""
        t = np.atleast_1d(np.asarray(t_s, float))
        e = self._interp(self.euler, t)
        return {"p": self._interp(self.p_m, t), "v": self._interp(self.v_m_s, t), "a": self._interp(self.a_m_s2, t),
                "R": rot_zyx(e[:, 0], e[:, 1], e[:, 2]), "w": self._interp(self.w_body_rad_s, t),
                "moving": self._interp(self.moving.astype(float), t) > 0.5}

    def tags_in_view(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, float))
        out = np.ones(t.shape, bool)
        for a, b in self.outages:
            out &= ~((t >= a) & (t < b))
        return out

    # ------------------------------------------------------------ the sensors' views

    def camera_pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(R_site_from_cam, p_cam_site) at motion time t_s."""
        s = self.state(t_s)
        R = s["R"][0]
        return R @ self.R_body_from_cam, s["p"][0] + R @ self.p_cam_in_body_m

    def ins_point(self, t_s) -> dict:
        """The INS's reference point and axes at times t_s (no INS errors): p, v (site), R_site_from_ins."""
        s = self.state(t_s)
        R = s["R"]
        lever = self.p_ins_in_body_m
        w_site = np.einsum("nij,nj->ni", R, s["w"])
        return {"p": s["p"] + R @ lever, "v": s["v"] + np.cross(w_site, R @ lever),
                "R": R @ self.R_body_from_ins, "w": s["w"] @ self.R_body_from_ins, "a": s["a"]}

    def imu_integrals(self, lat_deg: float, alt_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Cumulative integrals (fine grid) of the true inertial rate and specific force in body axes: their
        differences between two instants are the error-free delta-angle (small-angle) and delta-velocity."""
        from .imu_model import earth_rate_site, normal_gravity
        e = self.euler
        R = rot_zyx(e[:, 0], e[:, 1], e[:, 2])
        w_ie = earth_rate_site(lat_deg)
        g = np.array([0.0, 0.0, -normal_gravity(lat_deg, alt_m + self.preset.height_m)])
        w_ib = self.w_body_rad_s + np.einsum("nji,j->ni", R, w_ie)
        f_site = self.a_m_s2 - g + 2.0 * np.cross(w_ie, self.v_m_s)
        f_b = np.einsum("nji,nj->ni", R, f_site)
        dt = 1.0 / FINE_HZ
        return _cumtrapz(w_ib, dt), _cumtrapz(f_b, dt)

    # ------------------------------------------------------------ the rig file

    def rig_scene(self):  # noqa: ANN201 (tagscene.RigScene, imported lazily)
        from . import tagscene as ts
        return ts.RigScene(self.camera, self.tags, self.R_body_from_cam, self.p_cam_in_body_m)

    def rig_yaml(self, origin: tuple[float, float, float]) -> str:
        """The rig file of the run: tagscene's (site, camera, tags) and the INS mounting."""
        from . import tagscene as ts
        q = ts.rot_to_quat(self.R_body_from_ins)
        return (ts.rig_yaml(self.rig_scene(), origin) +
                "ins:                          # the INS's mounting (read by the simulator; the estimator ignores it)\n"
                f"  q_body_from_ins: [{', '.join(repr(float(x)) for x in q)}]\n"
                f"  p_ins_in_body_m: [{', '.join(repr(float(x)) for x in self.p_ins_in_body_m)}]\n")


def load_mounting(rig_yaml_path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R_body_from_cam, p_cam_in_body_m, R_body_from_ins, p_ins_in_body_m) from a rig file (without OpenCV)."""
    import yaml

    from .scoring import quat_to_rot
    with open(rig_yaml_path) as f:
        y = yaml.safe_load(f) or {}
    c, ins = y.get("camera") or {}, y.get("ins") or {}

    def rot(q):
        q = np.asarray(q, float)
        return quat_to_rot(q / np.linalg.norm(q))[0]
    return (rot(c.get("q_body_from_cam", [1, 0, 0, 0])), np.asarray(c.get("p_cam_in_body_m", [0, 0, 0]), float),
            rot(ins.get("q_body_from_ins", [1, 0, 0, 0])), np.asarray(ins.get("p_ins_in_body_m", [0, 0, 0]), float))


def from_args(name: str, duration_s: float, seed: int, rig_yaml_path: str | None = None,
              camera: bool = False) -> RigMotion:
    """The motion a simulator process rebuilds from its command line, with the rig file's mounting (and its camera,
    for the processes that render or project)."""
    m = RigMotion(name, duration_s, seed)
    if rig_yaml_path:
        m.R_body_from_cam, m.p_cam_in_body_m, m.R_body_from_ins, m.p_ins_in_body_m = load_mounting(rig_yaml_path)
        if camera:
            from . import tagscene as ts
            m.camera = ts.load_rig(rig_yaml_path).camera
    return m


def ins_errors(t_s: np.ndarray, seed: int) -> dict:
    """The INS's own errors at times t_s (s, increasing): position (m, ENU), attitude (deg: roll, pitch, heading),
    velocity (m/s, ENU); first-order Gauss-Markov with INS_ERR_TAU_S, seeded."""
    rng = np.random.default_rng([seed, 31])
    t = np.asarray(t_s, float)
    out = {}
    for key, sig in (("p", np.array(INS_POS_SIGMA_M)), ("att", np.array(INS_ATT_SIGMA_DEG)),
                     ("v", np.full(3, INS_VEL_SIGMA_M_S))):
        x = np.empty((len(t), 3))
        cur = rng.standard_normal(3) * sig
        prev = t[0] if len(t) else 0.0
        for i, ti in enumerate(t):
            phi = math.exp(-(ti - prev) / INS_ERR_TAU_S)
            cur = phi * cur + math.sqrt(1 - phi * phi) * sig * rng.standard_normal(3)
            x[i] = cur
            prev = ti
        out[key] = x
    return out


def heading_roll_pitch(R_site_from_ins: np.ndarray) -> tuple[float, float, float]:
    """iXblue heading (deg, clockwise from north), roll (port up) and pitch (bow down) of R_site_from_ins (ENU,
    INS axes x forward, y port, z up): ZYX angles about up, port, forward."""
    R = np.asarray(R_site_from_ins)
    yaw = math.atan2(R[1, 0], R[0, 0])
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    return (90.0 - math.degrees(yaw)) % 360.0, math.degrees(roll), math.degrees(pitch)
