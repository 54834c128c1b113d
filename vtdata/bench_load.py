"""Training samples/s: vt's episode-at-a-time loader against stock `LeRobotDataset.__getitem__`, side by side.

Both paths produce the same sample content (every key of a
`vtdata.loader.TrainingSamples` sample, including the misaligned partner's F/T
window and proprioception and the next frame's end-effector position), from
the same dataset, in the same run.

- loader: `TrainingSamples` from a cold cache (decoding included), in three
  orders: sequential; shuffled with `EpisodeBlockSampler`; fully random (a
  permutation of all frames); then sequential again (the first pass of a
  process is slower: it also first-touches its memory; "ratio" uses the first). Optionally also through a
  `DataLoader(num_workers=K, multiprocessing_context="spawn")`, with sequential
  batches and with `EpisodeBatchSampler` (shuffled; worker start-up included
  in samples_per_s, excluded from steady_samples_per_s).
- stock: `LeRobotDataset(root, video_backend="pyav")` (depth is an array in metres).
  stock_method "getitem+rows" (default): `ds[i]` for the frame, and for the
  partner and the next frame only their state and F/T rows through the stock
  `ds.select_columns([...])[j]` (the cheapest stock way to the same content).
  "getitem": `ds[j]` for each of those frames too (up to 3 `__getitem__`
  calls a sample, the plain way). The first stock item is a warm-up, not timed.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from pathlib import Path

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch is imported where it is used: `vt --help` builds this module's choices without it
    import torch

from vtdata import schema

STOCK_METHODS = {
    "getitem+rows": "ds[i] for the frame; partner and next-frame state/F-T via ds.select_columns([state, F/T])[j]",
    "getitem": "ds[i] for the frame, plus ds[partner] and ds[i + 1] (full __getitem__ calls) for their state/F-T",
}


def _stock_sample(ds, i: int, rows, method: str, length_of: dict[int, tuple[int, int]]) -> dict[str, torch.Tensor]:
    import torch

    """The TrainingSamples content of frame i, from stock LeRobotDataset calls only."""
    item = ds[i]
    partner = int(item[schema.PARTNER])
    episode = int(item["episode_index"])
    start, stop = length_of[episode]

    def numeric(j: int) -> tuple[torch.Tensor, torch.Tensor]:
        row = rows[j] if method == "getitem+rows" else ds[j]
        return row[schema.FORCE_TORQUE], row[schema.STATE]

    ft_p, state_p = numeric(partner) if partner >= 0 else (item[schema.FORCE_TORQUE], item[schema.STATE])
    ee_next = numeric(i + 1)[1][:3] if i + 1 < stop else item[schema.STATE][:3]
    return {
        "rgb": item[schema.RGB],
        "depth": item[schema.DEPTH].permute(2, 0, 1).contiguous(),
        "ft": item[schema.FORCE_TORQUE],
        "proprio": item[schema.STATE],
        "action": item[schema.ACTION],
        "flow": item[schema.FLOW].permute(2, 0, 1).contiguous(),
        "flow_mask": item[schema.FLOW_MASK].permute(2, 0, 1).to(torch.float32),
        "contact_next": item[schema.CONTACT_NEXT].to(torch.float32),
        "ee_next": ee_next,
        "ft_partner": ft_p,
        "proprio_partner": state_p,
        "has_partner": torch.tensor(float(partner >= 0)),
        "episode_index": item["episode_index"],
        "index": item["index"],
    }


@contextlib.contextmanager
def _datasets_cache(folder: Path | None):
    """Point HF datasets' Arrow cache (stock loading copies the data there) at `folder` for a while."""
    if folder is None:
        yield
        return
    import datasets.config

    saved = datasets.config.HF_DATASETS_CACHE
    datasets.config.HF_DATASETS_CACHE = Path(folder)
    try:
        yield
    finally:
        datasets.config.HF_DATASETS_CACHE = saved


def _time_loader(samples, order: list[int], budget_s: float | None = None) -> tuple[int, float, dict]:
    """(samples read, seconds, loader stats); with budget_s, stop once that much time has passed."""
    started = time.perf_counter()
    done = 0
    for i in order:
        samples[i]
        done += 1
        if budget_s is not None and time.perf_counter() - started > budget_s:
            break
    seconds = time.perf_counter() - started
    return done, seconds, dict(samples.stats)


def _time_workers(root: Path, workers: int, batch_size: int, cache_mb: float, count: int, shuffled: bool,
                  block_episodes: int, seed: int) -> dict:
    """Samples/s through a spawn DataLoader: sequential batches, or EpisodeBatchSampler's (shuffled)."""
    from torch.utils.data import DataLoader

    from vtdata.loader import EpisodeBatchSampler, TrainingSamples

    samples = TrainingSamples(root, cache_mb=cache_mb)
    if shuffled:
        sampler = EpisodeBatchSampler(samples, batch_size, num_workers=workers, block_episodes=block_episodes,
                                      seed=seed)
        loader = DataLoader(samples, batch_sampler=sampler, num_workers=workers, multiprocessing_context="spawn")
    else:
        loader = DataLoader(samples, batch_size=batch_size, sampler=list(range(count)), num_workers=workers,
                            multiprocessing_context="spawn")
    started = time.perf_counter()
    first = first_count = None
    seen = 0
    for batch in loader:
        seen += len(batch["index"])
        if first is None:
            first, first_count = time.perf_counter(), seen
        if seen >= count:
            break
    end = time.perf_counter()
    del loader
    steady = (seen - first_count) / (end - first) if end > first and seen > first_count else float("nan")
    return {"workers": workers, "batch_size": batch_size, "samples": seen,
            "sampler": "EpisodeBatchSampler" if shuffled else "sequential",
            "samples_per_s": seen / (end - started), "steady_samples_per_s": steady,
            "first_batch_s": first - started}


def bench_load(root: str | Path | None = None, frames: int = 1000, *, stock_frames: int = 50, workers: int = 0,
               batch_size: int = 32, cache_mb: float | None = None, block_episodes: int = 4, seed: int = 0,
               stock_method: str = "getitem+rows", image_size: int = 128, collect_episodes: int = 4,
               collect_steps: int = 250, random_budget_s: float = 10.0, progress=None) -> dict:
    """Samples/s of TrainingSamples and of stock LeRobotDataset on one dataset, and their ratio.

    root None: collect a temporary `image_size` px dataset of `collect_episodes`
    x up to `collect_steps` frames first (deleted afterwards). `frames`: samples
    each loader measurement reads (at most the dataset's frames); `stock_frames`:
    samples the (much slower) stock path reads. `workers` > 0 adds a measurement
    through a spawn DataLoader. The fully random order stops after
    `random_budget_s` seconds (it thrashes a cache smaller than the dataset).
    Returns a dict of figures; "ratio" is loader (sequential, cold cache, first
    pass) over stock samples/s.
    """
    import torch

    from vtdata.loader import DEFAULT_CACHE_MB, EpisodeBlockSampler, TrainingSamples

    for name, value, low in (("frames", frames, 1), ("stock_frames", stock_frames, 1), ("workers", workers, 0),
                             ("batch_size", batch_size, 1), ("block_episodes", block_episodes, 1),
                             ("collect_episodes", collect_episodes, 1), ("collect_steps", collect_steps, 2),
                             ("image_size", image_size, 8)):
        if not (isinstance(value, (int, np.integer)) and value >= low):
            raise ValueError(f"{name} must be a whole number >= {low}, got {value!r}")
    if not (isinstance(random_budget_s, (int, float)) and random_budget_s > 0):
        raise ValueError(f"random_budget_s must be a number > 0, got {random_budget_s!r}")
    if stock_method not in STOCK_METHODS:
        raise ValueError(f"unknown stock_method {stock_method!r}; choose one of: {', '.join(STOCK_METHODS)}")
    cache_mb = DEFAULT_CACHE_MB if cache_mb is None else cache_mb
    say = progress or (lambda message: None)

    tmp = None
    collected = None
    if root is None:
        from vtdata.collect import CollectConfig, collect

        tmp = Path(tempfile.mkdtemp(prefix="vt-bench-load-"))
        root = tmp / "dataset"
        say(f"collecting a {image_size} px dataset of {collect_episodes} episodes into {root} ...")
        started = time.perf_counter()
        collect(CollectConfig(policy="mixed", pegs=("square", "round"), episodes=collect_episodes, seed=seed,
                              max_steps=collect_steps, image_size=image_size),
                root, workers=min(2, os.cpu_count() or 1, collect_episodes))
        collected = time.perf_counter() - started
    root = Path(root)
    try:
        started = time.perf_counter()
        samples = TrainingSamples(root, cache_mb=cache_mb)
        init_s = time.perf_counter() - started
        samples[len(samples) - 1]  # warm-up: one-time imports (decoders, lerobot's depth helpers), not timed
        n = len(samples)
        count = min(frames, n)
        rng = np.random.default_rng(seed)
        orders = {
            "sequential": list(range(count)),
            "block_shuffled": list(EpisodeBlockSampler(samples, block_episodes, seed=seed))[:count],
            "random": rng.permutation(n)[:count].tolist(),
            # the first pass of a process also pays for first-touching its memory; a second cold-cache pass not
            "sequential_repeat": list(range(count)),
        }
        loader: dict[str, dict] = {}
        for name, order in orders.items():
            fresh = TrainingSamples(root, cache_mb=cache_mb)  # a cold cache for every order
            # A random order over more episodes than the cache holds decodes an episode almost every sample:
            # time-box it.
            done, seconds, stats = _time_loader(fresh, order, random_budget_s if name == "random" else None)
            loader[name] = {"samples": done, "seconds": seconds, "samples_per_s": done / seconds,
                            "episode_loads": stats["episode_loads"],
                            "decode_seconds": round(stats["load_seconds"], 4)}
            say(f"loader {name:17s} {loader[name]['samples_per_s']:9.1f} samples/s "
                f"({stats['episode_loads']} episode loads)")
        if workers > 0:
            for name, shuffled in (("workers_sequential", False), ("workers_episode_batches", True)):
                loader[name] = m = _time_workers(root, workers, batch_size, cache_mb, count, shuffled,
                                                 block_episodes, seed)
                say(f"loader {workers} spawn workers, {m['sampler']}: {m['samples_per_s']:.1f} samples/s "
                    f"(steady {m['steady_samples_per_s']:.1f} after the first batch at {m['first_batch_s']:.1f} s)")

        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        with _datasets_cache(tmp / "hf-datasets-cache" if tmp is not None else None):
            started = time.perf_counter()
            ds = LeRobotDataset("vt/bench-load", root=root, video_backend="pyav")
            rows = ds.select_columns([schema.STATE, schema.FORCE_TORQUE])
            stock_open_s = time.perf_counter() - started
            bounds = {int(e): (int(a), int(b)) for e, a, b in zip(ds.meta.episodes["episode_index"],
                                                                ds.meta.episodes["dataset_from_index"],
                                                                ds.meta.episodes["dataset_to_index"])}
            stock_count = min(stock_frames, n)
            order = list(range(stock_count))
            _stock_sample(ds, order[-1], rows, stock_method, bounds)  # warm-up, not timed
            started = time.perf_counter()
            partners = 0
            for i in order:
                sample = _stock_sample(ds, i, rows, stock_method, bounds)
                partners += int(sample["has_partner"])
            stock_s = time.perf_counter() - started
            del ds, rows
        stock_rate = stock_count / stock_s
        result = {
            "command": "bench load",
            "dataset": str(root) if tmp is None else "(temporary)",
            "collected_s": collected,
            "episodes": len(samples.episodes),
            "dataset_frames": n,
            "image_size": samples.image_size[0],
            "video_backend": samples.video_backend,
            "cache_mb": cache_mb,
            "block_episodes": block_episodes,
            "loader_init_s": init_s,  # the first TrainingSamples of the process (includes imports)
            "loader": loader,
            "loader_samples_per_s": loader["sequential"]["samples_per_s"],
            "loader_block_shuffled_samples_per_s": loader["block_shuffled"]["samples_per_s"],
            "loader_random_samples_per_s": loader["random"]["samples_per_s"],
            "loader_sequential_repeat_samples_per_s": loader["sequential_repeat"]["samples_per_s"],
            "stock_method": stock_method,
            "stock_method_detail": STOCK_METHODS[stock_method],
            "stock_open_s": stock_open_s,
            "stock_samples": stock_count,
            "stock_samples_with_partner": partners,
            "stock_samples_per_s": stock_rate,
            "ratio": loader["sequential"]["samples_per_s"] / stock_rate,
            "ratio_block_shuffled": loader["block_shuffled"]["samples_per_s"] / stock_rate,
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
        }
        say(f"stock  ({stock_method}) {stock_rate:9.1f} samples/s; ratio {result['ratio']:.1f}x")
        return result
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
