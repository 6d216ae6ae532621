"""Time ``EquirectRenderer.render`` per condition on a synthetic town of ~40k triangles.

python eval/bench_render.py                       # all outdoor conditions, 1024 x 512
python eval/bench_render.py --conditions night fog --frames 10
python eval/bench_render.py --profile sunny_noon  # pyinstrument (or cProfile) breakdown
python eval/bench_render.py --save-dir /tmp/bench # also write one PNG per condition
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, make_pose
from i3dslam.sim.conditions import get_condition, outdoor_conditions
from i3dslam.sim.materials import Material
from i3dslam.sim.mesh import MeshBuilder, TriangleMesh
from i3dslam.sim.render import EquirectRenderer

FACADES = (Material.FACADE_PLASTER, Material.FACADE_BRICK, Material.FACADE_GLASS)


def build_bench_world(seed: int = 0) -> tuple[TriangleMesh, np.ndarray]:
    """Ground height field, ~40 buildings, ~60 trees, lamp poles. -> (mesh, lamps_xyz [L, 3])."""
    rng = np.random.default_rng(seed)
    b = MeshBuilder()
    xs = ys = np.linspace(-120.0, 120.0, 121)
    z = 0.4 * np.sin(xs[None, :] / 11.0) * np.cos(ys[:, None] / 13.0)
    z[np.abs(ys) < 6.0, :] = 0.0  # a flat street along x
    cell_mat = np.full((120, 120), Material.GRASS, np.int16)
    yc = 0.5 * (ys[1:] + ys[:-1])
    cell_mat[np.abs(yc) < 4.0, :] = Material.ASPHALT
    cell_mat[(np.abs(yc) >= 4.0) & (np.abs(yc) < 6.0), :] = Material.SIDEWALK
    b.add_heightfield(xs, ys, z, cell_mat)
    lamps = []
    for i in range(40):
        side = 1 if i % 2 else -1
        x = -100.0 + 5.0 * i + rng.uniform(-1.0, 1.0)
        size = rng.uniform([8.0, 6.0, 6.0], [14.0, 12.0, 24.0])
        y = side * (8.0 + size[1] / 2 + rng.uniform(0.0, 4.0))
        oid = b.add_box([x, y, size[2] / 2], size, FACADES[i % 3], yaw_rad=rng.uniform(-0.1, 0.1))
        b.add_box(
            [x, y, size[2] + 0.2],
            size * [1.02, 1.02, 0.0] + [0, 0, 0.4],
            Material.ROOF,
            object_id=oid,
        )
    for _ in range(60):
        x, y = rng.uniform(-110.0, 110.0), rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 30.0)
        h = rng.uniform(2.0, 4.0)
        b.add_cylinder([x, y, 0.0], 0.2, h, Material.BARK, segments=8)
        r = rng.uniform(1.5, 3.0)
        b.add_ellipsoid(
            [x, y, h + r * 0.8], [r, r, 1.2 * r], Material.FOLIAGE, rings=10, segments=16
        )
    for x in np.arange(-100.0, 101.0, 20.0):
        for side in (-1.0, 1.0):
            b.add_cylinder([x, side * 5.0, 0.0], 0.08, 6.0, Material.METAL_POLE, segments=6)
            b.add_box([x, side * 4.6, 6.0], [0.5, 1.0, 0.2], Material.LAMP_HEAD)
            lamps.append([x, side * 4.4, 5.8])
    b.add_box([3.0, -2.0, 0.75], [4.2, 1.8, 1.5], Material.CAR_PAINT)
    return b.build(), np.asarray(lamps)


def bench_poses(n_frames: int) -> list[np.ndarray]:
    """A camera walking along the street at 1.6 m, 0.12 m per frame."""
    R = R_world_cam_from_yaw_pitch_roll(0.2, 0.0, 0.0)
    return [make_pose(R, [-10.0 + 0.12 * k, 1.0, 1.6]) for k in range(n_frames)]


def time_condition(
    mesh: TriangleMesh, lamps: np.ndarray, name: str, width: int, height: int, n_frames: int
) -> tuple[float, float, float, float, np.ndarray]:
    """-> (min and median wall ms/frame after the first, CPU ms/frame, first-frame ms, image).

    The minimum is the least disturbed by other processes on a shared machine; CPU time
    counts both Embree threads and both shading threads.
    """
    renderer = EquirectRenderer(mesh, get_condition(name), width, height, 0, lamps)
    times, cpu, image = [], [], None
    for k, T in enumerate(bench_poses(n_frames + 1)):
        t0, c0 = time.perf_counter(), time.process_time()
        image = renderer.render(T, k)
        times.append(1000.0 * (time.perf_counter() - t0))
        cpu.append(1000.0 * (time.process_time() - c0))
    rest = times[1:]
    return min(rest), float(np.median(rest)), float(np.median(cpu[1:])), times[0], image


def profile_condition(
    mesh: TriangleMesh, lamps: np.ndarray, name: str, width: int, height: int
) -> None:
    renderer = EquirectRenderer(mesh, get_condition(name), width, height, 0, lamps)
    poses = bench_poses(11)
    renderer.render(poses[0], 0)
    try:
        from pyinstrument import Profiler
    except ImportError:
        import cProfile

        cProfile.runctx(
            "[renderer.render(T, k) for k, T in enumerate(poses)]",
            globals(),
            locals(),
            sort="cumtime",
        )
        return
    profiler = Profiler(interval=0.0005)
    profiler.start()
    for k, T in enumerate(poses[1:]):
        renderer.render(T, k + 1)
    profiler.stop()
    print(profiler.output_text(unicode=False, color=False))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--conditions", nargs="*", default=outdoor_conditions())
    parser.add_argument("--width", type=int, default=1024)
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--profile", metavar="CONDITION", default=None)
    parser.add_argument("--save-dir", type=Path, default=None)
    args = parser.parse_args()
    width, height = args.width, args.width // 2
    mesh, lamps = build_bench_world()
    print(f"bench world: {mesh.n_triangles} triangles, {len(lamps)} lamps, {width}x{height}")
    if args.profile:
        profile_condition(mesh, lamps, args.profile, width, height)
        return
    for name in args.conditions:
        best, med, cpu, first, image = time_condition(mesh, lamps, name, width, height, args.frames)
        print(
            f"{name:>14s}: min {best:6.1f}  median {med:6.1f} ms/frame  cpu {cpu:6.1f} ms"
            f"  (first frame {first:6.1f} ms, incl. shadow map)"
        )
        if args.save_dir is not None:
            import cv2

            args.save_dir.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(args.save_dir / f"{name}.png"), image[..., ::-1])


if __name__ == "__main__":
    main()
