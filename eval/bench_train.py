"""Benchmark: training throughput (samples/s) of each stage of ``i3dslam train``, and where
the time goes.

Builds synthetic ``TrainingSamples`` of realistic size in memory (random images and ranges,
``--traversals`` parallel traversals of ``--samples`` samples in all, 12 rotations; or a
samples file with ``--samples-file``), a ``Trainer`` with a train preset's settings, then
times ``--steps`` batches of stage 1 (transfer) and of stage 2 (tuples, L_Joint), one
hard-negative mining pass, and the loading / augmentation of a stage-2 batch alone.
``--profile`` adds a torch.profiler table of the top operators of each stage. Prints a
markdown table and writes JSON.

    .venv/bin/python eval/bench_train.py --config i3dloc_small --out runs/bench_train
    .venv/bin/python eval/bench_train.py --config i3dloc_general --out runs/bench_train_general
    .venv/bin/python eval/bench_train.py --recall CKPT --recall-data data/general/val

``--recall`` skips the timing and prints the sample-level recall of a checkpoint on world
files instead (``i3dslam/train/validate.py``: first traversal's ranges as the map, the other
traversals' images as queries).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from i3dslam.train import load_train_config
from i3dslam.train.trainer import Trainer
from i3dslam.train.tuples import TrainingSamples
from i3dslam.train.worlds import synthetic_world


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def timed_cpu(fn) -> tuple[float, float]:
    """Wall and this thread's CPU seconds of ``fn()`` (with 1 torch thread the CPU time
    leaves out the time other jobs held the core on a shared machine)."""
    t0, c0 = time.perf_counter(), time.thread_time()
    fn()
    return time.perf_counter() - t0, time.thread_time() - c0


def stage_rates(trainer: Trainer, steps: int, profile: bool, repeats: int = 1) -> dict:
    """Samples/s of each stage over ``steps`` batches (after one warm-up batch); the best of
    ``repeats`` timings (the timeit convention: on a shared CPU the least disturbed one)."""
    cfg = trainer.config
    out: dict = {}
    stages = {"transfer": cfg.transfer_stage, "descriptor": cfg.descriptor_stage}
    for name, stage in stages.items():
        if name == "transfer" and not trainer.model.has_transfer:
            continue
        run_epoch = trainer.transfer_epoch if name == "transfer" else trainer.descriptor_epoch

        def epoch(advance, run_epoch=run_epoch):
            return run_epoch(advance)

        pool = len(trainer.samples) if name == "transfer" else len(trainer.sampler.anchors)
        per = stage.model_copy(update={"samples_per_epoch": min(pool, stage.batch_size)})
        trainer.config = cfg.model_copy(update={f"{name}_stage": per})
        epoch(lambda n=1: None)  # warm-up
        trainer.config = cfg.model_copy(
            update={
                f"{name}_stage": stage.model_copy(
                    update={"samples_per_epoch": steps * stage.batch_size}
                )
            }
        )
        if profile:
            from torch.profiler import ProfilerActivity
            from torch.profiler import profile as torch_profile

            with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
                seconds = timed(lambda: epoch(lambda n=1: None))
            out[f"{name}_profile"] = prof.key_averages().table(
                sort_by="self_cpu_time_total", row_limit=15
            )
        else:
            runs = [timed_cpu(lambda: epoch(lambda n=1: None)) for _ in range(repeats)]
            seconds = min(wall for wall, _ in runs)
            cpu = min(c for _, c in runs)
            out[f"{name}_samples_per_cpu_s"] = steps * stage.batch_size / cpu
        out[f"{name}_samples_per_s"] = steps * stage.batch_size / seconds
        out[f"{name}_ms_per_step"] = 1e3 * seconds / steps
        trainer.config = cfg
    return out


def loading_rate(trainer: Trainer, steps: int) -> float:
    """Milliseconds per stage-2 batch spent only drawing tuples, gathering and augmenting
    (thread CPU time: the loading runs in this thread)."""
    B = trainer.config.descriptor_stage.batch_size

    def load():
        for _ in range(steps):
            t = trainer.sampler.sample(trainer.sampler.anchors[:B], trainer.rng)
            parts = (t.anchor, t.rotated, t.positives, t.negatives)
            s = np.concatenate([p[0].reshape(-1) for p in parts])
            r = np.concatenate([p[1].reshape(-1) for p in parts])
            trainer.image_batch(s, r), trainer.range_batch(s, r)

    return 1e3 * timed_cpu(load)[1] / steps


def recall_main(args) -> None:
    from i3dslam.models import load_checkpoint
    from i3dslam.train.validate import sample_recall
    from i3dslam.train.worlds import gather_samples

    torch.set_num_threads(args.threads or 1)
    model, _, _ = load_checkpoint(args.recall)
    samples, _, _ = gather_samples(args.recall_data, load_dataset=None)
    result = sample_recall(model, samples, args.radius_m)
    print(f"\nSample recall within {args.radius_m} m, {args.recall}\n")
    print("| world | map | queries | recall@1 | recall@1% |\n|---|---:|---:|---:|---:|")
    for name, r in result.items():
        print(
            f"| {name} | {r.get('map', '')} | {r.get('queries', '')} | "
            f"{100 * r['recall@1']:.1f} % | {100 * r['recall@1%']:.1f} % |"
        )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "recall_samples.json").write_text(json.dumps(result, indent=2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="i3dloc_small", help="train preset or YAML")
    parser.add_argument("--samples", type=int, default=900, help="synthetic samples")
    parser.add_argument("--traversals", type=int, default=6)
    parser.add_argument("--samples-file", type=Path, default=None, help="a samples .npz")
    parser.add_argument("--steps", type=int, default=10, help="timed batches per stage")
    parser.add_argument("--threads", type=int, default=None, help="default: the config's")
    parser.add_argument("--repeats", type=int, default=1, help="best of this many timings")
    parser.add_argument("--profile", action="store_true", help="torch.profiler tables")
    parser.add_argument("--out", type=Path, default=None, help="folder for bench_train.json")
    parser.add_argument("--recall", type=Path, default=None, help="checkpoint to evaluate")
    parser.add_argument("--recall-data", type=Path, nargs="+", default=[], help="world files")
    parser.add_argument("--radius-m", type=float, default=5.0, help="recall radius")
    args = parser.parse_args()
    if args.recall is not None:
        return recall_main(args)
    config = load_train_config(args.config)
    torch.set_num_threads(args.threads or config.threads)
    size = config.model.height
    if args.samples_file is not None:
        with np.load(args.samples_file) as f:
            samples = TrainingSamples.load(args.samples_file, str(f["key"]))
    else:
        samples = synthetic_world(args.samples, args.traversals, size)
    trainer = Trainer(config, samples, torch.device(config.device))
    result = {
        "config": args.config,
        "samples": len(samples),
        "threads": torch.get_num_threads(),
        "load_avg_1min": os.getloadavg()[0],
        "torch": torch.__version__,
    }
    result["mining_s"] = timed(trainer.mine_hard_negatives)
    result["loading_ms_per_descriptor_step"] = loading_rate(trainer, args.steps)
    result |= stage_rates(trainer, args.steps, args.profile, args.repeats)
    d = config.descriptor_stage
    n2 = d.samples_per_epoch or len(trainer.sampler.anchors)
    t = config.transfer_stage
    n1 = t.samples_per_epoch or len(samples)
    est = t.epochs * n1 / result.get("transfer_samples_per_s", float("inf")) + d.epochs * (
        n2 / result["descriptor_samples_per_s"] + result["mining_s"]
    )
    result["estimated_run_min"] = est / 60
    print(
        f"\nTraining throughput, preset {args.config}, {len(samples)} samples, "
        f"{result['threads']} threads, load {result['load_avg_1min']:.1f}\n"
    )
    print("samples/s of wall time [of the thread's CPU time]\n")
    print("| stage 1 samples/s | stage 2 tuples/s | stage-2 loading ms/step | mining s | run min |")
    print("|---:|---:|---:|---:|---:|")
    nan = float("nan")
    print(
        f"| {result.get('transfer_samples_per_s', nan):.1f} "
        f"[{result.get('transfer_samples_per_cpu_s', nan):.1f}] "
        f"| {result['descriptor_samples_per_s']:.1f} "
        f"[{result.get('descriptor_samples_per_cpu_s', nan):.1f}] "
        f"| {result['loading_ms_per_descriptor_step']:.1f} | {result['mining_s']:.1f} "
        f"| {result['estimated_run_min']:.1f} |"
    )
    for key in ("transfer_profile", "descriptor_profile"):
        if key in result:
            print(f"\n{key}\n{result[key]}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        path = args.out / "bench_train.json"
        path.write_text(json.dumps(result, indent=2))
        print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
