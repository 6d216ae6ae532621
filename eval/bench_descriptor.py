"""Benchmark: descriptor extraction time, i3dLoc vs a VGG16-conv5 + NetVLAD baseline.

Times ``describe_images`` (i3dLoc: transfer + spherical CNN + NetVLAD) and
``describe_ranges`` (spherical CNN + NetVLAD) of the shipped i3dLoc architecture against the
image branch of the NetVLAD baseline with a VGG16 backbone (conv5_3, random init, same
64 x 64 input, same K), in eval mode under ``torch.inference_mode``, at batch 1 and at a
larger batch (ms per image = time per call / batch). Prints a markdown table and writes
JSON. Issue target: <= 5 ms per image on the 2-core CPU.

    .venv/bin/python eval/bench_descriptor.py --out runs/bench_descriptor
    .venv/bin/python eval/bench_descriptor.py --config i3dloc_general   # a preset's model
    .venv/bin/python eval/bench_descriptor.py --ckpt i3dslam/checkpoints/i3dloc_*.pt
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch

from i3dslam.models import CNNConfig, ModelConfig, count_parameters, get_model, load_checkpoint
from i3dslam.models.config import TransferConfig


def time_per_image_ms(fn, batch: torch.Tensor, min_time_s: float, blocks: int = 5) -> dict:
    """ms per image: best and median over ``blocks`` timing blocks (after two warm-up calls),
    wall clock and CPU time of this thread (``cpu_best``).

    The best block is the timeit convention: on a machine shared with other jobs it is the
    one least disturbed by them; the median shows how much they disturbed the rest. The
    thread's CPU time leaves out the time other jobs held the core (with 1 torch thread).
    """
    per_block, cpu_block = [], []
    with torch.inference_mode():
        fn(batch)
        fn(batch)
        for _ in range(blocks):
            reps, start, cpu_start = 0, time.perf_counter(), time.thread_time()
            while reps < 1 or time.perf_counter() - start < min_time_s / blocks:
                fn(batch)
                reps += 1
            per_block.append(1e3 * (time.perf_counter() - start) / reps / batch.shape[0])
            cpu_block.append(1e3 * (time.thread_time() - cpu_start) / reps / batch.shape[0])
    return {"best": min(per_block), "median": statistics.median(per_block), "cpu": min(cpu_block)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64, help="the batched size")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads; on a busy shared CPU 2 threads stall at batch 1 (spin-waits)",
    )
    parser.add_argument("--min-time-s", type=float, default=1.0, help="per measurement")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", type=Path, default=None, help="folder for bench_descriptor.json")
    parser.add_argument(
        "--config", default=None, help="time this train preset's model (default: the shipped one)"
    )
    parser.add_argument(
        "--ckpt", type=Path, nargs="+", default=[], help="time these checkpoints (no VGG row)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    # the shipped checkpoint's architecture (local-contrast input normalization included)
    shipped = ModelConfig(name="i3dloc", transfer=TransferConfig(input_norm="local_contrast"))
    if args.config is not None:
        from i3dslam.train import load_train_config

        shipped = load_train_config(args.config).model
    ours = get_model(shipped, device=args.device).eval()
    if args.ckpt:
        cases = {}  # (descriptor fn, channels, module counted, model: its input size)
        for path in args.ckpt:
            model = load_checkpoint(path, args.device)[0]
            cases[f"{path.stem} images"] = (model.describe_images, 3, model, model)
            cases[f"{path.stem} ranges"] = (model.describe_ranges, 1, model, model)
    else:
        vgg = get_model(
            ModelConfig(name="netvlad", cnn=CNNConfig(backbone="vgg16")), device=args.device
        ).eval()
        cases = {
            "i3dLoc images (transfer + spherical + NetVLAD)": (ours.describe_images, 3, ours, ours),
            "i3dLoc ranges (spherical + NetVLAD)": (ours.describe_ranges, 1, ours, ours),
            "VGG16-conv5 + NetVLAD images": (vgg.describe_images, 3, vgg.image_branch, vgg),
        }
    rows = []
    for name, (fn, channels, module, model) in cases.items():
        row = {"model": name, "params": count_parameters(module), "descriptor_dim": None}
        H, W = model.height, model.width  # VGG: always 64 x 64
        for b in (1, args.batch):
            x = torch.rand(b, channels, H, W, device=args.device)
            ms = time_per_image_ms(fn, x, args.min_time_s)
            row[f"ms_per_image_b{b}"], row[f"ms_per_image_b{b}_median"] = ms["best"], ms["median"]
            row[f"cpu_ms_per_image_b{b}"] = ms["cpu"]
        row["descriptor_dim"] = int(fn(torch.rand(1, channels, H, W, device=args.device)).shape[1])
        rows.append(row)
    base = rows[-1]
    for row in rows:
        for b in (1, args.batch):
            row[f"speedup_vs_vgg_b{b}"] = base[f"ms_per_image_b{b}"] / row[f"ms_per_image_b{b}"]

    b = args.batch
    H, W = ours.height, ours.width
    print(
        f"\nDescriptor extraction, {H}x{W} input (VGG 64x64), {args.threads} threads, "
        f"device {args.device}\n"
    )
    print("ms per image: best block (median block) [thread CPU time, best block]\n")
    print(f"| model | params | D | ms/img b1 | ms/img b{b} | speedup vs last row b1 | b{b} |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        b1, bb = (
            f"{r[f'ms_per_image_b{n}']:.2f} ({r[f'ms_per_image_b{n}_median']:.2f}) "
            f"[{r[f'cpu_ms_per_image_b{n}']:.2f}]"
            for n in (1, b)
        )
        print(
            f"| {r['model']} | {r['params']:,} | {r['descriptor_dim']} | {b1} | {bb} "
            f"| {r['speedup_vs_vgg_b1']:.1f}x | {r[f'speedup_vs_vgg_b{b}']:.1f}x |"
        )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        result = {
            "height": H,
            "width": W,
            "threads": args.threads,
            "device": args.device,
            "batch": b,
            "torch": torch.__version__,
            "load_avg_1min": os.getloadavg()[0],
            "cpu_count": os.cpu_count(),
            "rows": rows,
        }
        path = args.out / "bench_descriptor.json"
        path.write_text(json.dumps(result, indent=2))
        print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
