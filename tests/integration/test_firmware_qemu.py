"""The sync board image, cross-built by `make firmware`, boots in QEMU (netduinoplus2: an STM32F405) and talks on
its UART: the banner, then trigger telegrams that the shared parser (build/bin/sb_dump) accepts."""
import os
import shutil
import subprocess
import time

import pytest

from rigsync import paths

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PORT = os.path.join(REPO, "firmware", "port", "stm32f4")

pytestmark = [
    pytest.mark.skipif(shutil.which("qemu-system-arm") is None, reason="qemu-system-arm missing (tools/setup/deps.sh)"),
    pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="gcc-arm-none-eabi missing"),
]


def test_firmware_image_boots_in_qemu_and_sends_its_banner_and_telegrams(tmp_path):
    out = tmp_path / "img"
    r = subprocess.run(["make", "-C", PORT, f"BUILD={out}"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "rigsync-syncboard.elf" in r.stdout and "text" in r.stdout, "make did not print the image size"
    uart = tmp_path / "uart.bin"
    q = subprocess.Popen(["qemu-system-arm", "-M", "netduinoplus2", "-kernel", str(out / "rigsync-syncboard.elf"),
                          "-nographic", "-monitor", "none", "-serial", f"file:{uart}",
                          # virtual time from the instructions run: a busy host cannot make the guest late
                          "-icount", "shift=4,sleep=off"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not uart.exists() or uart.stat().st_size < 400):
            time.sleep(0.2)
    finally:
        q.kill()
        q.wait()
    dump = subprocess.run([os.path.join(paths.BUILD, "bin", "sb_dump"), str(uart)], capture_output=True, text=True,
                          timeout=30)
    assert dump.returncode == 0, dump.stderr
    lines = dump.stdout.splitlines()
    assert "text rigsync sync board, protocol 1" in lines, dump.stdout[:500]
    assert any(l.startswith("text port stm32f4, timer ") for l in lines)
    trig = [dict(zip(l.split()[1::2], map(lambda v: int(v, 0), l.split()[2::2]))) for l in lines
            if l.startswith("trigger ")]
    assert len(trig) >= 3, dump.stdout[:800]
    assert [t["seq"] for t in trig] == list(range(len(trig))), "telegram seqs are not 0, 1, 2, ..."
    assert trig[0]["flags"] & 0x10, "the first telegram after power-up does not say RESTARTED"
    assert trig[0]["ns"] == 0, "the first trigger is not on a second's edge"
    assert all(t["ns"] % 100_000_000 == 0 for t in trig), "triggers off the 10 Hz grid"
    assert lines[-1].split()[3] == "0", f"CRC errors on the UART: {lines[-1]}"
