"""Benchmark: simulate one 300 m camera traversal at 10 Hz, 1024x512 (issue target: <= 5 min).

Times the whole path a user runs — world build, trajectory, rendering in ``--workers``
processes, PNG encoding and writing — plus the LiDAR mapping traversal separately, and
writes the numbers as JSON. Besides wall time it reports CPU time per frame (this process
and its render workers): on a shared machine that is the figure to compare.

    .venv/bin/python eval/bench_sim.py --out runs/bench_sim
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

from i3dslam.config import SimConfig, load_preset
from i3dslam.dataset import CameraMeta, DatasetWriter, SequenceMeta
from i3dslam.progress import NoProgress
from i3dslam.sim.simulate import build_map, render_traversal
from i3dslam.sim.worlds import build_world


def cpu_seconds() -> float:
    """User + system CPU time of this process and of its reaped children (render workers)."""
    own, children = (
        resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
    )
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="campus")
    parser.add_argument("--route-length-m", type=float, default=300.0)
    parser.add_argument("--condition", default="sunny_noon")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--max-frames", type=int, default=None, help="cut short (quick check)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/bench_sim"))
    args = parser.parse_args()

    base = load_preset("sim", "paper", SimConfig)
    config = base.model_copy(
        update={"workers": args.workers, "max_frames_per_traversal": args.max_frames}
    )
    result: dict = {
        "world": args.world,
        "route_length_m": args.route_length_m,
        "condition": args.condition,
        "workers": args.workers,
        "width": config.camera.width,
        "height": config.camera.height,
        "rate_hz": config.camera.rate_hz,
    }
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        world = build_world(args.world, args.seed, args.route_length_m)
        result["world_build_s"] = time.perf_counter() - t0
        result["triangles"] = world.static_mesh.n_triangles
        writer = DatasetWriter(tmp)

        t0 = time.perf_counter()
        build_map(world, config, args.seed, writer, NoProgress())
        result["lidar_mapping_s"] = time.perf_counter() - t0

        meta = SequenceMeta(
            world=args.world,
            condition=args.condition,
            camera=CameraMeta(
                width=config.camera.width,
                height=config.camera.height,
                rate_hz=config.camera.rate_hz,
            ),
        )
        seq = writer.sequence("bench", meta, config.png_compression)
        t0, cpu0 = time.perf_counter(), cpu_seconds()
        traj = render_traversal(
            world, args.condition, 0, False, config, args.seed, seq, NoProgress()
        )
        seq.finish(traj)
        render_s, render_cpu_s = time.perf_counter() - t0, cpu_seconds() - cpu0
        result["frames"] = len(traj)
        result["traversal_length_m"] = traj.path_length_m()
        result["traversal_s"] = render_s
        result["ms_per_frame"] = 1000.0 * render_s / len(traj)
        result["traversal_cpu_s"] = render_cpu_s
        result["cpu_ms_per_frame"] = 1000.0 * render_cpu_s / len(traj)
        result["total_s"] = result["world_build_s"] + render_s
        result["target_s"] = 300.0
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_sim.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
