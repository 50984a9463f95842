"""rigsync-web: a small read-only HTTP service showing the rig's state, fed from LCM, pushed by server-sent events.

GET only: `/` the page, `/events` a text/event-stream of the state (JSON, every `--period` s), `/state.json`
one snapshot, `/frame.png` the latest camera thumbnail. Anything else is 404; other methods 501 (read-only).
"""
from __future__ import annotations

import json
import os
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from .state import RigState

DEFAULT_PORT = 8076
DEFAULT_BIND = "127.0.0.1"
PAGE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "page.html")


def sd_notify(msg: str) -> None:
    """Tells systemd (Type=notify) READY=1, WATCHDOG=1, STOPPING=1; nothing without NOTIFY_SOCKET."""
    path = os.environ.get("NOTIFY_SOCKET")
    if not path:
        return
    if path.startswith("@"):
        path = "\0" + path[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
            s.sendto(msg.encode(), path)
    except OSError:
        pass


def lcm_url_with_buffer(url: str, recv_buf: int) -> str:
    """Adds recv_buf_size= to a udpm URL that has none (whole camera frames need a large socket buffer)."""
    if not url.startswith("udpm://") or "recv_buf_size=" in url or recv_buf <= 0:
        return url
    return url + ("&" if "?" in url else "?") + f"recv_buf_size={recv_buf}"


class StatusServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, addr: tuple[str, int], state: RigState, period_s: float) -> None:
        self.address_family = socket.AF_INET6 if ":" in addr[0] else socket.AF_INET
        self.state = state
        self.period_s = period_s
        self.stopping = threading.Event()
        with open(PAGE, "rb") as f:
            self.page = f.read()
        super().__init__(addr, Handler)


class Handler(BaseHTTPRequestHandler):
    server: StatusServer
    protocol_version = "HTTP/1.1"

    def log_message(self, fmt: str, *args: object) -> None:  # quiet: the journal is not an access log
        pass

    def _send(self, code: int, ctype: str, body: bytes) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_HEAD(self) -> None:
        self.do_GET()

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        st = self.server.state
        if path in ("/", "/index.html"):
            self._send(200, "text/html; charset=utf-8", self.server.page)
        elif path == "/state.json":
            self._send(200, "application/json", json.dumps(st.snapshot()).encode())
        elif path == "/frame.png":
            png = st.frame_png()
            if png is None:
                self._send(404, "text/plain", b"no camera frame yet\n")
            else:
                self._send(200, "image/png", png)
        elif path == "/events":
            self._events()
        else:
            self._send(404, "text/plain", b"not found\n")

    def _events(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        try:
            self.wfile.write(b"retry: 1000\n\n")
            while not self.server.stopping.is_set():
                body = json.dumps(self.server.state.snapshot())
                self.wfile.write(f"data: {body}\n\n".encode())
                self.wfile.flush()
                self.server.stopping.wait(self.server.period_s)
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            pass


def lcm_loop(lc: object, state: RigState, stopping: threading.Event, alive: list[float]) -> None:
    while not stopping.is_set():
        lc.handle_timeout(200)
        alive[0] = time.monotonic()


def serve(bind: str, port: int, lcm_url: str, log_dir: str, period_s: float = 0.25, health_timeout_s: float = 2.5,
          recv_buf: int = 16 * 1024 * 1024, ready: threading.Event | None = None,
          stop: threading.Event | None = None) -> int:
    import lcm

    import rigsync
    rigsync.require_types()
    types = {n: getattr(rigsync, n) for n in rigsync.LCM_TYPE_NAMES}
    state = RigState(types, log_dir, health_timeout_s=health_timeout_s)
    lc = lcm.LCM(lcm_url_with_buffer(lcm_url, recv_buf))
    lc.subscribe(".*", lambda ch, data: state.on_message(ch, data))
    srv = StatusServer((bind, port), state, period_s)
    stopping = srv.stopping if stop is None else stop
    srv.stopping = stopping
    alive = [time.monotonic()]
    threading.Thread(target=lcm_loop, args=(lc, state, stopping, alive), daemon=True, name="lcm").start()
    web = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.2}, daemon=True, name="http")
    web.start()
    host, real_port = srv.server_address[:2]
    print(f"rigsync-web: http://{host}:{real_port}/ (LCM {lcm_url}, logs {log_dir})", flush=True)
    sd_notify("READY=1")
    if ready is not None:
        ready.port = real_port
        ready.set()
    try:
        while not stopping.wait(1.0):
            # the watchdog is fed only while the LCM thread turns
            if time.monotonic() - alive[0] < 5.0:
                sd_notify("WATCHDOG=1")
    except KeyboardInterrupt:
        pass
    finally:
        sd_notify("STOPPING=1")
        stopping.set()
        srv.shutdown()
        srv.server_close()
    return 0
