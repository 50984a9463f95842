"""Inputs the refit fuzz target (tests/fuzz/fuzz_py_tools.py) found that crashed the offline re-fits: each must
give a fit or no fit, never an exception."""
import numpy as np

from rigsync.export import camfit, timefit


def test_device_refit_survives_host_times_that_run_backwards_over_the_tick_segment():
    # host 0 then 5 s then back to just under 5 s: the tick came out negative and the envelope's x descending
    dev = np.array([4_999_999_991] * 32 + list(range(4_999_999_992, 5_000_000_001)), np.int64)
    host = np.array([0, 5_000_000_005] + [4_999_999_991] * 30 + list(range(4_999_999_992, 5_000_000_001)), np.int64)
    sync = np.zeros(len(dev), np.int8)
    r = timefit.DeviceClockRefit("X")
    r.add(dev, host, host, sync)
    r.finish(None)
    if r.ready:
        best, done = r.apply(dev, host, host, sync)
        assert len(best) == len(dev) == len(done)


def test_camera_refit_survives_locked_frames_that_share_one_host_time():
    # three LOCKED frames, no PPS, every host time equal: the detrend's polyfit met a singular system
    z = np.zeros(3, np.int64)
    online = np.full(3, 18_000_000_000, np.int64)
    sync = np.ones(3, np.int8)
    cam = camfit.CameraFrameRefit("CAM")
    cam.add(z, z, online, sync, np.full(3, 100.0), np.full(3, -1, np.int64))
    cam.finish(None, camfit.CameraHealth())
    assert cam.stats is not None
    if cam.ready:
        best, _ = cam.apply(z, z, online, sync)
        assert len(best) == 3
