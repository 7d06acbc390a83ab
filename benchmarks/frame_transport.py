"""Sending a full-resolution frame to a frame client on this machine: TCP vs shared memory, same run.

The harness's own local client (``python -m nav_under_test.transport.client`` in a child process,
started through ``navigator.client_command`` so that both paths are the same program, one with
``--no-shm``) gets 2028 x 1520 RGB frames (9.25 MB) from a NetworkHost (harness/hosting/network.py)
over loopback. The navigator does nothing (``NullNavigator`` below), so what is timed is the transport.
Printed as JSON:

1. **lockstep**: ``--frames`` frames to each path, the paths alternating frame by frame (so both see
   the same load): per frame ``prepare_ms`` (NetworkHost.prepare: encoding the FRAME; done ahead of
   time while rendering in real-time mode), ``send_ms`` (NetworkHost.submit: on TCP the socket send
   of 9.25 MB, on shm the copy into a free slot and a ~140-byte FRAME) and ``round_trip_ms``
   (submit -> RESULT: the client received the frame, copied it out of the slot on shm, and answered),
   mean / p50 / p95 / max, and the TCP / shm ratios of their means.
2. **realtime**: ``--realtime-frames`` frames at 30 fps through harness.hosting.realtime to each
   path in turn (TCP first), a 256 MiB render-ahead buffer: frames delivered / skipped by the
   harness's pacer, ``send_ms``, and the frame path the report names.

The host's load (``os.getloadavg``) before and after is in the output: this project's machine has two
shared cores, so compare the ratios of one run, not numbers across runs.

    .venv/bin/python benchmarks/frame_transport.py [--frames 40] [--realtime-frames 90] [--jpeg]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for p in (str(ROOT), str(HERE)):
    if p not in sys.path:
        sys.path.insert(0, p)

WIDTH, HEIGHT, FPS = 2028, 1520, 30.0
KIND = "frame_transport:NullNavigator"


class NullParams(BaseModel):
    model_config = ConfigDict(extra="forbid")


class NullNavigator:
    """Returns no estimate: the client answers each frame at once (RESULT PROCESSED, no pose)."""

    Params = NullParams

    def __init__(self, params: NullParams | None = None) -> None:
        self.params = params

    def reset(self, calibration) -> None:
        pass

    def process(self, frame, sensors):
        return None

    def close(self) -> None:
        pass


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    if not len(v):
        return {"n": 0}
    return {"mean": round(float(v.mean()), 2), "p50": round(float(np.percentile(v, 50)), 2),
            "p95": round(float(np.percentile(v, 95)), 2), "max": round(float(v.max()), 2), "n": int(len(v))}


def _calibration():
    from nav_under_test.contract.navigator import CameraCalibration

    return CameraCalibration(width_px=WIDTH, height_px=HEIGHT, fx_px=1500.0, fy_px=1500.0, cx_px=WIDTH / 2,
                             cy_px=HEIGHT / 2, fps=FPS, body_from_cam=np.eye(4))


def _host(path: str, log_dir: Path, target: str):
    from harness.hosting.network import NetworkHost
    from harness.hosting.section import NavigatorSection
    from nav_under_test.contract.bridge_config import BridgeConfig

    flags = {"tcp": "--no-shm", "shm": "", "tcp+jpeg": "--jpeg"}[path]
    command = (f"{sys.executable} -u -m nav_under_test.transport.client --connect {{connect}} --plugin frame_transport "
               f"--mavlink none --name 'benchmark client ({path})' {flags}")
    section = NavigatorSection(kind=KIND, isolation="network", client_command=command, timeout_s=30.0)
    host = NetworkHost(section, BridgeConfig(), target, log_dir / f"navigator_{path.replace('+', '_')}.log")
    host.start(_calibration())
    if host.frame_path != path:
        raise RuntimeError(f"asked for the {path} path, got {host.frame_path} ({host.frame_path_note})")
    return host


def _frames(n: int, image: np.ndarray):
    from harness.frames.source import SimFrame
    from nav_under_test.contract.navigator import Frame, Sensors

    sensors = Sensors(baro_alt_m=100.0, attitude_ned_from_body=np.eye(3), imu=np.zeros((10, 7)))
    for i in range(n):
        t = i / FPS
        yield SimFrame(Frame(i, t, image, f"{i:06d}.png"), t, np.eye(4), np.eye(4), sensors, 0.0)


def lockstep(hosts: dict, image: np.ndarray, n: int) -> dict:
    """Frame i to every path (order alternating), each sent and answered before the next."""
    times = {path: {"prepare_ms": [], "send_ms": [], "round_trip_ms": []} for path in hosts}
    paths = list(hosts)
    for k, sim in enumerate(_frames(n + 2, image)):
        for path in (paths if k % 2 == 0 else paths[::-1]):
            host = hosts[path]
            t0 = time.perf_counter()
            data = host.prepare(sim.frame, sim.sensors)
            t1 = time.perf_counter()
            host.submit(sim.frame.index, data)
            t2 = time.perf_counter()
            while not any(r.result.frame_index == sim.frame.index for r in host.poll(10.0)):
                pass
            t3 = time.perf_counter()
            if k >= 2:  # two warm-up frames
                times[path]["prepare_ms"].append((t1 - t0) * 1e3)
                times[path]["send_ms"].append((t2 - t1) * 1e3)
                times[path]["round_trip_ms"].append((t3 - t1) * 1e3)
    return {path: {name: _stats(v) for name, v in t.items()} for path, t in times.items()}


def realtime(host, image: np.ndarray, n: int) -> dict:
    from harness.hosting.realtime import RealtimeClock, realtime_steps

    steps = realtime_steps(_frames(n, image), host, None, RealtimeClock(), FPS, buffer_bytes=256 << 20)
    for _ in steps:
        pass
    s = steps.summary()
    keep = ("frame_path", "frames_delivered", "frames_skipped_by_harness", "frames_processed",
            "frames_dropped_by_navigator", "fps_delivered", "send_ms", "round_trip_ms", "transport_mb", "shm_mb")
    return {k: s[k] for k in keep}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=40, help="lockstep frames per path (after 2 warm-up)")
    ap.add_argument("--realtime-frames", type=int, default=90, help="real-time frames per path (0: skip)")
    ap.add_argument("--jpeg", action="store_true", help="also the tcp+jpeg path (JPEG q90 encoded by the harness)")
    args = ap.parse_args(argv)

    from harness.scenario import allow_plugins

    allow_plugins(["frame_transport"])
    image = np.random.default_rng(0).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    paths = ["tcp", "shm"] + (["tcp+jpeg"] if args.jpeg else [])
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a MAVLink target nobody needs (no estimates)
    udp.bind(("127.0.0.1", 0))
    target = f"udpout:127.0.0.1:{udp.getsockname()[1]}"
    load_before = os.getloadavg()
    report = {"frame": {"width": WIDTH, "height": HEIGHT, "channels": 3, "bytes": int(image.nbytes)},
              "host": {"cpus": os.cpu_count(), "load_before": [round(x, 2) for x in load_before]}}
    with tempfile.TemporaryDirectory(prefix="frame_transport_") as tmp:
        hosts = {}
        try:
            for path in paths:
                hosts[path] = _host(path, Path(tmp), target)
            report["lockstep"] = lockstep(hosts, image, args.frames)
        finally:
            for host in hosts.values():
                host.close()
        if args.realtime_frames > 0:
            report["realtime"] = {}
            for path in paths:
                host = _host(path, Path(tmp), target)
                try:
                    report["realtime"][path] = realtime(host, image, args.realtime_frames)
                finally:
                    host.close()
    udp.close()
    ls = report["lockstep"]

    def ratio(name: str) -> float | None:
        a, b = ls["tcp"][name].get("mean"), ls["shm"][name].get("mean")
        return round(a / b, 2) if a and b else None

    report["tcp_over_shm"] = {name: ratio(name) for name in ("prepare_ms", "send_ms", "round_trip_ms")}
    tcp_total = [ls["tcp"]["prepare_ms"]["mean"] + ls["tcp"]["send_ms"]["mean"]]
    shm_total = [ls["shm"]["prepare_ms"]["mean"] + ls["shm"]["send_ms"]["mean"]]
    report["tcp_over_shm"]["prepare_plus_send"] = round(tcp_total[0] / shm_total[0], 2)
    report["host"]["load_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
