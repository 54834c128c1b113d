"""`vt bench load`: training samples/s of vt's loader against stock LeRobotDataset, side by side.

Wired into pipelines/cli.py under the `bench` group with
``add_bench_load(bench_subparsers, common)``. The command prints its figures and
returns a dict (the caller prints it as the last JSON line with --json). Bad
input raises ValueError.
"""

from __future__ import annotations

import argparse

from pipelines.argtypes import bounded, non_negative_int, positive_int
import sys
from typing import Any




def cmd_bench_load(args) -> dict[str, Any]:
    from vtdata.bench_load import bench_load

    if args.dataset is None and args.frames is not None and args.frames > args.episodes * args.max_steps:
        raise ValueError(f"--frames {args.frames} is more than the temporary dataset can hold "
                         f"(--episodes {args.episodes} x --max-steps {args.max_steps}); raise those or lower --frames")
    quiet = getattr(args, "quiet", False)
    result = bench_load(
        args.dataset, frames=args.frames or 1000, stock_frames=args.stock_frames, workers=args.workers,
        batch_size=args.batch_size, cache_mb=args.cache_mb, block_episodes=args.block_episodes, seed=args.seed,
        stock_method=args.stock_method, image_size=args.image_size, collect_episodes=args.episodes,
        collect_steps=args.max_steps, progress=None if quiet else (lambda m: print(m, file=sys.stderr)))
    loader = result["loader"]
    print(f"dataset {result['dataset']}: {result['episodes']} episodes, {result['dataset_frames']} frames, "
          f"{result['image_size']} px; RGB decoded with {result['video_backend']}, depth with pyav")
    for name in ("sequential", "block_shuffled", "random", "sequential_repeat"):
        m = loader[name]
        print(f"loader {name:17s} {m['samples_per_s']:9.1f} samples/s  ({m['samples']} samples, "
              f"{m['episode_loads']} episode decodes, cold cache of {result['cache_mb']:g} MB)")
    for name in ("workers_sequential", "workers_episode_batches"):
        if name in loader:
            m = loader[name]
            print(f"loader {m['workers']} spawn workers   {m['samples_per_s']:9.1f} samples/s  ({m['sampler']}, "
                  f"batches of {m['batch_size']}; steady {m['steady_samples_per_s']:.1f} after the first batch at "
                  f"{m['first_batch_s']:.1f} s)")
    print(f"stock  LeRobotDataset    {result['stock_samples_per_s']:9.1f} samples/s  ({result['stock_samples']} "
          f"samples; {result['stock_method_detail']})")
    print(f"loader / stock: {result['ratio']:.1f}x sequential, {result['ratio_block_shuffled']:.1f}x block-shuffled")
    return result


def add_bench_load(bench_subparsers, common: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add `load` to the `vt bench` group: `vt bench load [--dataset DIR] [--frames N] [--workers K] [--json]`."""
    from vtdata.bench_load import STOCK_METHODS

    p = bench_subparsers.add_parser(
        "load", parents=[common], help="training samples/s: vt's loader against stock LeRobotDataset",
        description="Training samples/s of vtdata.loader.TrainingSamples (sequential, block-shuffled and random "
                    "order, cold cache) next to stock LeRobotDataset.__getitem__ producing the same sample "
                    "content (with the misaligned partner's F/T and proprioception), on the same dataset in one "
                    "run, and their ratio. Without --dataset a temporary 128 px dataset is collected first.")
    p.add_argument("--dataset", default=None, metavar="DIR", help="a vt dataset (default: collect a temporary one)")
    p.add_argument("--frames", type=positive_int, default=None, help="samples per loader measurement (default: 1000)")
    p.add_argument("--stock-frames", type=positive_int, default=50, help="samples the stock path reads (default: 50)")
    p.add_argument("--workers", type=non_negative_int, default=0,
                   help="also measure a spawn DataLoader with this many workers (default: 0, none)")
    p.add_argument("--batch-size", type=positive_int, default=32, help="DataLoader batch size (default: 32)")
    p.add_argument("--cache-mb", type=float, default=None, help="decoded-episode cache per process (default: 512)")
    p.add_argument("--block-episodes", type=positive_int, default=4,
                   help="episodes per shuffled block of EpisodeBlockSampler (default: 4)")
    p.add_argument("--stock-method", choices=sorted(STOCK_METHODS), default="getitem+rows",
                   help="how stock gets the partner's and next frame's state and F/T (default: getitem+rows)")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--image-size", type=bounded(int, 8, False, "a whole number >= 8"), default=128, help="temporary dataset: pixels (default: 128)")
    p.add_argument("--episodes", type=positive_int, default=4, help="temporary dataset: episodes (default: 4)")
    p.add_argument("--max-steps", type=bounded(int, 2, False, "a whole number >= 2"), default=250, help="temporary dataset: steps at most (default: 250)")
    p.set_defaults(func=cmd_bench_load)
    return p
