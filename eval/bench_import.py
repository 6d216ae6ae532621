"""Benchmark: ``import rosbag`` frames/s and ``map import`` of a large LAS file.

1. ``--frames`` distinct 1024x512 JPEG frames as ``sensor_msgs/CompressedImage`` in a ROS 1
   bag and a ROS 2 (sqlite3) bag -> ``import_rosbag`` wall time -> frames/s (target >= 100).
2. A ``--map-points`` LAS file (laspy, written chunk by chunk: a 400 m x 400 m ground with
   building walls) -> ``import_map`` at 0.1 m voxels in a child process -> wall time and
   the child's CPU seconds and peak RSS (targets: 50 M points in <= 2 min, <= 4 GB).

The machine is shared: the 1-minute load average before each stage is reported beside it.

    .venv/bin/python eval/bench_import.py --work data/bench_import --out runs/bench_import
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

W, H = 1024, 512


def _frames(n: int) -> list[bytes]:
    """``n`` distinct smooth-with-detail 1024x512 JPEGs (quality 90), like a 360 camera's."""
    rng = np.random.default_rng(0)
    base = cv2.resize(rng.integers(0, 255, (32, 64, 3), dtype=np.uint8), (W, H))
    noise = rng.integers(0, 40, (H, W, 3), dtype=np.uint8)
    out = []
    for k in range(n):
        img = np.roll(base, 4 * k, axis=1) + np.roll(noise, k, axis=0)
        out.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
    return out


def write_bag(path: Path, ros: int, jpegs: list[bytes]) -> Path:
    from rosbags.typesys import Stores, get_typestore

    if ros == 1:
        from rosbags.rosbag1 import Writer

        store, writer = get_typestore(Stores.ROS1_NOETIC), Writer(path)
        ser = store.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        store, writer = get_typestore(Stores.ROS2_HUMBLE), Writer(path, version=9)
        ser = store.serialize_cdr
    T = store.types
    with writer:
        conn = writer.add_connection(
            "/cam/compressed", "sensor_msgs/msg/CompressedImage", typestore=store
        )
        for k, data in enumerate(jpegs):
            t_ns = 1_700_000_000_000_000_000 + k * 100_000_000
            stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
            extra = {"seq": k} if ros == 1 else {}
            header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam", **extra)
            msg = T["sensor_msgs/msg/CompressedImage"](
                header=header, format="jpeg", data=np.frombuffer(data, np.uint8)
            )
            writer.write(conn, t_ns, ser(msg, conn.msgtype))
    return path


def bench_rosbag(work: Path, n_frames: int) -> dict:
    from i3dslam.io.rosbag import import_rosbag

    jpegs = _frames(n_frames)
    result = {
        "frames": n_frames,
        "frame_size": f"{W}x{H}",
        "mean_jpeg_kb": float(np.mean([len(j) for j in jpegs]) / 1024),
    }
    for ros, name in ((1, "ros1.bag"), (2, "ros2")):
        bag = write_bag(work / name, ros, jpegs)
        load = os.getloadavg()[0]
        start, cpu = time.perf_counter(), time.process_time()
        import_rosbag([bag], work / "ds", "/cam/compressed", name=f"ros{ros}", overwrite=True)
        wall = time.perf_counter() - start
        result[f"ros{ros}"] = {
            "wall_sec": wall,
            "fps": n_frames / wall,
            "cpu_fps": n_frames / (time.process_time() - cpu),
            "load_avg_1min": load,
        }
    return result


def write_las(path: Path, n_points: int, chunk: int = 5_000_000) -> Path:
    """A ground plane of 400 m x 400 m with walls of 10 m every 20 m, written in chunks."""
    import laspy

    header = laspy.LasHeader(point_format=0, version="1.2")
    header.scales, header.offsets = [0.001] * 3, [0.0] * 3
    rng = np.random.default_rng(0)
    with laspy.open(path, mode="w", header=header) as writer:
        for start in range(0, n_points, chunk):
            n = min(chunk, n_points - start)
            p = rng.uniform([-200, -200, 0], [200, 200, 0.05], (n, 3))
            wall = rng.random(n) < 0.3
            p[wall, 0] = np.round(p[wall, 0] / 20.0) * 20.0
            p[wall, 2] = rng.uniform(0, 10, wall.sum())
            points = laspy.ScaleAwarePointRecord.zeros(n, header=header)
            points.x, points.y, points.z = p[:, 0], p[:, 1], p[:, 2]
            writer.write_points(points)
    return path


def _child_cpu_sec() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def bench_map(work: Path, n_points: int) -> dict:
    las = work / "map.las"
    if not las.is_file():
        start = time.perf_counter()
        write_las(las, n_points)
        print(f"wrote {las} in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    load = os.getloadavg()[0]
    code = (
        "import sys, time; from i3dslam.io.pointcloud import import_map;"
        " t = time.perf_counter(); import_map(sys.argv[1], sys.argv[2], voxel_m=0.1);"
        " print(time.perf_counter() - t)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(las), str(work / "map_ds")],
        check=True,
        capture_output=True,
        text=True,
    )
    from i3dslam.map_io import read_map_pcd

    n_voxels = len(read_map_pcd(work / "map_ds" / "map" / "map.pcd"))
    return {
        "points": n_points,
        "las_mb": las.stat().st_size / 2**20,
        "voxel_m": 0.1,
        "voxels": n_voxels,
        "wall_sec": float(proc.stdout.split()[-1]),
        "cpu_sec": _child_cpu_sec(),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
        "load_avg_1min": load,
        "load_avg_1min_after": os.getloadavg()[0],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="scratch folder (bags, LAS)")
    parser.add_argument("--out", type=Path, required=True, help="folder of bench_import.json")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--map-points", type=int, default=50_000_000)
    parser.add_argument("--skip-map", action="store_true")
    parser.add_argument("--skip-rosbag", action="store_true")
    args = parser.parse_args()
    for stale in ("ros1.bag", "ros2", "ds", "map_ds"):
        shutil.rmtree(args.work / stale, ignore_errors=True) if (args.work / stale).is_dir() else (
            args.work / stale
        ).unlink(missing_ok=True)
    args.work.mkdir(parents=True, exist_ok=True)
    result: dict = {"cpus": os.cpu_count()}
    if not args.skip_rosbag:
        result["rosbag"] = bench_rosbag(args.work, args.frames)
    if not args.skip_map:
        result["map_import"] = bench_map(args.work, args.map_points)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_import.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
