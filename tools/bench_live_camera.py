"""Benchmark the live camera path: a 640x360 video through MoveNet in its own process, with
13 IMUs at 60 Hz arriving over UDP, both stamped on arrival (wall clock), as a webcam and a
sensor bridge would be.

    python tools/bench_live_camera.py [--video FILE] [--model movenet-lightning]
        [--duration 60] [-o REPORT.json]

The video is the real Sports2D walk (../shared/data/sports2d/demo.mp4) scaled to 640x360,
played forward and back to the duration; the IMUs are a simulated straight walk sent at real
time. The two are not of the same motion: the poses are not meaningful, the timing is what is
measured (camera frame read -> pose out, fps end to end, IMU sample -> pose, CPU), by
``fgposer live --udp-in ... --camera VIDEO --report``. The numbers are written to
docs/live.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEMO_VIDEO = ROOT.parent / "shared" / "data" / "sports2d" / "demo.mp4"
SIZE = (640, 360)


def make_video(src: Path, dst: Path, duration_s: float) -> float:
    cap = cv2.VideoCapture(str(src))
    fps = float(cap.get(cv2.CAP_PROP_FPS))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(cv2.resize(frame, SIZE, interpolation=cv2.INTER_AREA))
    if not frames:
        sys.exit(f"bench_live_camera: no frame could be read from {src}")
    out = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), fps, SIZE)
    n, k = int(duration_s * fps), 0
    while n > 0:
        for frame in (frames if k % 2 == 0 else frames[::-1])[:n]:
            out.write(frame)
        n -= len(frames)
        k += 1
    out.release()
    return fps


def make_setup(root: Path, duration_s: float) -> Path:
    from fgposer.camera import Camera
    from fgposer.io.camera_rig import save_camera_rig
    from fgposer.sim.cameras import ring_cameras

    ring = ring_cameras(1)[0]
    K = ring.K.copy()
    K[:2] *= SIZE[0] / ring.width_px
    save_camera_rig([Camera(ring.name, *SIZE, K, ring.dist, ring.R_cam_world,
                            ring.t_cam_world)], root / "rig.toml")
    subprocess.run([sys.executable, "-m", "fgposer", "simulate", "--cameras",
                    str(root / "rig.toml"), "--duration", str(duration_s + 5), "--path",
                    "straight", "-o", str(root / "setup")], check=True, capture_output=True)
    return root / "setup"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--video", type=Path, default=DEMO_VIDEO)
    parser.add_argument("--model", default="movenet-lightning")
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--method", default="fixed-lag")
    parser.add_argument("-o", "--output", type=Path)
    args = parser.parse_args()
    if not args.video.is_file():
        sys.exit(f"bench_live_camera: no video at {args.video} (../shared/data beside the "
                 f"repository, or pass --video)")
    from fgposer.live.udp import UdpSender, imu_message
    from fgposer.recording import load_recording

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        make_video(args.video, root / "video.mp4", args.duration)
        rec = load_recording(make_setup(root, args.duration))
        proc = subprocess.Popen(
            [sys.executable, "-m", "fgposer", "live", "--udp-in", "127.0.0.1:0", "--camera",
             str(root / "video.mp4"), "--setup", str(root / "setup"), "--model", args.model,
             "--method", args.method, "--clock-offset-ms", "0", "--pose", "tpose",
             "--idle-s", "1", "--report", str(root / "report.json")],
            stderr=subprocess.PIPE, text=True)
        port = None
        for line in proc.stderr:
            print(line, end="", file=sys.stderr)
            if "listening on" in line:
                port = int(line.rsplit(":", 1)[1])
            if "in its own process" in line:
                break
        if port is None:
            proc.wait()
            sys.exit("bench_live_camera: fgposer live did not start")
        # the IMUs as a bridge sends them: each sample stamped when it goes out
        imus = list(rec.imus.items())
        t_rec = next(iter(rec.imus.values())).t_s
        start = time.perf_counter()
        with UdpSender("127.0.0.1", port) as tx:
            for i, t in enumerate(t_rec):
                if t - t_rec[0] > args.duration:
                    break
                delay = start + (t - t_rec[0]) - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                now = time.perf_counter()
                for name, imu in imus:
                    j = min(i, len(imu.t_s) - 1)
                    tx.send(imu_message(name, now, imu.quat_wxyz[j], imu.acc_m_s2[j]))
        for line in proc.stderr:
            print(line, end="", file=sys.stderr)
        proc.wait()
        report = json.loads((root / "report.json").read_text())
    report.update(video=f"{args.video.name} scaled to {SIZE[0]}x{SIZE[1]}", model=args.model,
                  method=args.method, duration_s=args.duration,
                  machine_cores=len(__import__("os").sched_getaffinity(0)))
    text = json.dumps(report, indent=2)
    print(text)
    if args.output:
        args.output.write_text(text)
    ok = (report["camera_fps"] or 0) >= 30 * 0.98 and (report["camera_latency_ms_p95"] or
                                                       np.inf) <= 80
    print(f"camera {report['camera_fps']:.1f} fps, frame to pose p95 "
          f"{report['camera_latency_ms_p95']:.1f} ms: "
          f"{'meets' if ok else 'misses'} the target (>= 30 fps, p95 <= 80 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
