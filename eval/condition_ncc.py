"""How strongly do conditions change appearance while geometry stays identical?

At the same poses of one traversal, renders every condition twice (two camera seeds: other
exposure / white-balance jitter, noise and particles) and reports the mean normalized
cross-correlation (NCC) of 64x64 greyscale images: same condition (seed vs seed) and across
conditions. Also checks that every condition gives the identical range image.

    .venv/bin/python eval/condition_ncc.py --out runs/condition_ncc
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from i3dslam.sim.conditions import indoor_conditions, outdoor_conditions
from i3dslam.sim.dynamics import dynamic_objects_mesh
from i3dslam.sim.render import EquirectRenderer
from i3dslam.sim.trajectory import camera_trajectory
from i3dslam.sim.worlds import build_world

SIZE = 64


def grey64(rgb: np.ndarray) -> np.ndarray:
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
    return cv2.resize(grey, (SIZE, SIZE), interpolation=cv2.INTER_AREA)


def ncc(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    return float((a * b).sum() / (np.sqrt((a * a).sum() * (b * b).sum()) + 1e-12))


def measure(
    world_name: str,
    route_length_m: float,
    conditions: list[str],
    n_poses: int,
    width: int,
    seed: int,
) -> dict:
    world = build_world(world_name, seed, route_length_m)
    traj = camera_trajectory(
        world,
        rate_hz=10.0,
        speed_mps=1.2,
        eye_height_m=1.6,
        roll_pitch_jitter_deg=2.0,
        casual_yaw_deg=15.0,
        lateral_offset_m=1.0,
        reverse=False,
        seed=seed,
    )
    poses = traj.T_world_cam[np.linspace(0, len(traj) - 1, n_poses).astype(int)]
    dynamics = dynamic_objects_mesh(world, seed=seed)
    from i3dslam.sim.conditions import get_condition

    images: dict[tuple[str, int], list[np.ndarray]] = {}
    ranges = {}
    for name in conditions:
        for cam_seed in (1, 2):
            renderer = EquirectRenderer(
                world.static_mesh,
                get_condition(name),
                width,
                width // 2,
                seed=cam_seed,
                lamps_xyz=world.lamps_xyz,
                dynamic_mesh=dynamics,
                floor_height_m=world.floor_height_m,
            )
            images[name, cam_seed] = [grey64(renderer.render(T, i)) for i, T in enumerate(poses)]
            if cam_seed == 1:
                ranges[name] = np.stack([renderer.range_image(T) for T in poses])
    same = {
        c: float(np.mean([ncc(a, b) for a, b in zip(images[c, 1], images[c, 2])]))
        for c in conditions
    }
    cross = {
        f"{c}|{d}": float(np.mean([ncc(a, b) for a, b in zip(images[c, 1], images[d, 1])]))
        for i, c in enumerate(conditions)
        for d in conditions[i + 1 :]
    }
    ref = ranges[conditions[0]]
    same_miss = {c: np.array_equal(np.isinf(r), np.isinf(ref)) for c, r in ranges.items()}
    finite = np.isfinite(ref)
    geometry_diff = max(float(np.abs(r[finite] - ref[finite]).max()) for r in ranges.values())
    if not all(same_miss.values()):
        geometry_diff = float("inf")
    return {
        "world": world_name,
        "n_poses": n_poses,
        "render_width": width,
        "same_condition_ncc": same,
        "cross_condition_ncc": cross,
        "mean_same_condition_ncc": float(np.mean(list(same.values()))),
        "mean_cross_condition_ncc": float(np.mean(list(cross.values()))),
        "max_range_image_difference_m": geometry_diff,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=30)
    parser.add_argument("--width", type=int, default=512)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/condition_ncc"))
    args = parser.parse_args()
    outdoor = [c for c in outdoor_conditions()]
    results = [
        measure("campus", 150.0, outdoor, args.poses, args.width, args.seed),
        measure("multistory", 60.0, list(indoor_conditions()), args.poses, args.width, args.seed),
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "condition_ncc.json").write_text(json.dumps(results, indent=2))
    for r in results:
        print(
            f"## {r['world']}: mean NCC same condition {r['mean_same_condition_ncc']:.3f}, "
            f"across conditions {r['mean_cross_condition_ncc']:.3f}, "
            f"max range-image difference {r['max_range_image_difference_m']:.3g} m"
        )
        print("| condition | same-condition NCC | mean NCC vs other conditions |")
        print("|---|---|---|")
        for c, s in r["same_condition_ncc"].items():
            others = [v for k, v in r["cross_condition_ncc"].items() if c in k.split("|")]
            print(f"| {c} | {s:.3f} | {np.mean(others):.3f} |")


if __name__ == "__main__":
    main()
