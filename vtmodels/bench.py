"""`vt bench train`: representation-training samples/s, measured side by side in one run.

1. model: the full model (all four modalities, PoE, every head and loss) trained at ``batch_size`` and
   ``image_size`` on one fixed in-memory batch: PyTorch's default layout (NCHW, eager - what a plain port
   of the released code runs) against vt's trainer layout (channels_last, the same computation). Both next
   to the authors' released model on this 2-core machine, ~76 samples/s at batch 64, 128 px (figure from
   the representation issue; 592 MFLOP a sample forward and backward).
2. loader: training steps with batches from vt's loader (TrainingSamples, episode-block shuffled global
   batches assembled in the trainer's background thread, decoded episodes cached) against the same
   batches held in memory, through the trainer's own step. "cold" repeats the loader run from an empty
   cache (what the first epoch pays for decoding).

Runs alternate (A, B, A, B, ...) and medians are reported, so drift on a shared machine hits both.
"""

from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import torch

REFERENCE_SAMPLES_PER_S = 76.0  # authors' released model, batch 64, 128 px, this 2-core machine (issue text)


def synthetic_batch(batch_size: int, image_size: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """A raw batch with the loader's keys and plausible ranges (images in [0, 1], depth in m, 0/1 labels)."""
    g = torch.Generator().manual_seed(seed)
    b, s = batch_size, image_size
    return {
        "rgb": torch.rand(b, 3, s, s, generator=g), "depth": 0.5 + 2 * torch.rand(b, 1, s, s, generator=g),
        "ft": torch.randn(b, 32, 6, generator=g), "proprio": torch.randn(b, 13, generator=g),
        "action": torch.randn(b, 3, generator=g) * 0.01, "flow": torch.randn(b, 2, s, s, generator=g),
        "flow_mask": (torch.rand(b, 1, s, s, generator=g) > 0.5).float(),
        "contact_next": (torch.rand(b, generator=g) > 0.5).float(), "ee_next": torch.randn(b, 3, generator=g),
        "ft_partner": torch.randn(b, 32, 6, generator=g), "proprio_partner": torch.randn(b, 13, generator=g),
        "has_partner": torch.ones(b), "episode_index": torch.zeros(b, dtype=torch.int64),
        "index": torch.arange(b),
    }


def _identity_stats(config) -> dict:
    return {"ft": (torch.zeros(6), torch.ones(6)), "proprio": (torch.zeros(config.proprio_dim),
                                                               torch.ones(config.proprio_dim)),
            "action": (torch.zeros(config.action_dim), torch.ones(config.action_dim))}


class _Trainer:
    """The trainer's step (vtmodels.train), on a fresh model and Adam."""

    def __init__(self, config, channels_last: bool, stats: dict | None = None, seed: int = 0):
        from vtmodels.model import MultimodalModel

        torch.manual_seed(seed)
        self.config = config
        self.channels_last = channels_last
        self.model = MultimodalModel(config)
        if channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.model.train()
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=1e-4)
        self.stats = stats or _identity_stats(config)

    def step(self, raw: dict) -> float:
        from vtmodels.losses import compute_losses
        from vtmodels.train import prepare_batch

        batch = prepare_batch(raw, self.stats, self.config, channels_last=self.channels_last)
        terms = compute_losses(self.model(batch), batch, self.config)
        self.optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        self.optimizer.step()
        return float(terms["total"].detach())


def _timed_steps(trainer: _Trainer, batches) -> tuple[float, int]:
    started = time.perf_counter()
    n = 0
    for raw in batches:
        trainer.step(raw)
        n += int(raw["contact_next"].shape[0])
    return time.perf_counter() - started, n


def bench_model(batch_size: int = 64, image_size: int = 128, steps: int = 8, repeats: int = 3,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    from vtmodels.model import ModelConfig

    config = ModelConfig(image_size=image_size)
    raw = synthetic_batch(batch_size, image_size)
    trainers = {"default_nchw": _Trainer(config, channels_last=False),
                "vt_channels_last": _Trainer(config, channels_last=True)}
    for t in trainers.values():  # warm-up: first-call allocations and oneDNN primitive creation
        t.step(raw)
        t.step(raw)
    rates: dict[str, list[float]] = {k: [] for k in trainers}
    for r in range(repeats):
        for name, trainer in trainers.items():
            seconds, n = _timed_steps(trainer, [raw] * steps)
            rates[name].append(n / seconds)
            if progress:
                progress(f"model round {r + 1}/{repeats}: {name} {n / seconds:.1f} samples/s")
    med = {k: statistics.median(v) for k, v in rates.items()}
    params = sum(p.numel() for p in trainers["vt_channels_last"].model.parameters())
    return {"batch_size": batch_size, "image_size": image_size, "steps": steps, "repeats": repeats,
            "parameters": params, "samples_per_s": med, "runs": rates,
            "speedup_vs_default": med["vt_channels_last"] / med["default_nchw"],
            "reference_samples_per_s": REFERENCE_SAMPLES_PER_S,
            "vs_reference": med["vt_channels_last"] / REFERENCE_SAMPLES_PER_S,
            "threads": torch.get_num_threads()}


def bench_loader(root: Path, batch_size: int = 64, steps: int = 8, repeats: int = 3, seed: int = 0,
                 progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    from vtdata.loader import TrainingSamples
    from vtmodels.model import ModelConfig
    from vtmodels.train import _collate, _stats_tensors, epoch_batches, iterate_batches, normalization_stats

    samples = TrainingSamples(root, cache_mb=1e6)
    size = samples.image_size[0]
    config = ModelConfig(image_size=size)
    stats = _stats_tensors(normalization_stats(root, samples.episodes))
    batches = epoch_batches(samples, batch_size, shuffle=True, seed=seed, epoch=0, block_episodes=16)
    batches = [b for b in batches if len(b) == batch_size][:steps]
    if not batches:
        raise ValueError(f"{root} has fewer than {batch_size} frames: use a larger dataset or --batch-size")
    trainer = _Trainer(config, channels_last=True, stats=stats)

    def cold_run() -> tuple[float, int]:
        fresh = TrainingSamples(root, cache_mb=1e6)
        return _timed_steps(trainer, iterate_batches(fresh, batches))

    cold_seconds, cold_n = cold_run()  # also warms the model; its rate is reported as "cold"
    memory = [_collate(samples, b) for b in batches]  # decodes into `samples`' cache as well
    trainer.step(memory[0])
    rates: dict[str, list[float]] = {"memory": [], "loader": []}
    for r in range(repeats):
        for name in ("memory", "loader"):
            source = memory if name == "memory" else iterate_batches(samples, batches)
            seconds, n = _timed_steps(trainer, source)
            rates[name].append(n / seconds)
            if progress:
                progress(f"loader round {r + 1}/{repeats}: {name} {n / seconds:.1f} samples/s")
    med = {k: statistics.median(v) for k, v in rates.items()}
    return {"dataset": str(root), "frames": len(samples), "image_size": size, "batch_size": batch_size,
            "steps": len(batches), "repeats": repeats, "samples_per_s": med, "runs": rates,
            "cold_loader_samples_per_s": cold_n / cold_seconds,
            "loader_over_memory": med["loader"] / med["memory"],
            "slowdown_percent": 100.0 * (1.0 - med["loader"] / med["memory"])}


def bench_train(dataset=None, *, batch_size: int = 64, image_size: int = 128, steps: int = 8, repeats: int = 3,
                episodes: int = 6, max_steps: int = 120, seed: int = 0,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Both benchmarks; without `dataset` a temporary one is collected (episodes x max_steps at image_size)."""
    from vtmodels.train import _dataset_path

    tmp = None
    try:
        if dataset is None:
            from vtdata.collect import CollectConfig, collect

            tmp = Path(tempfile.mkdtemp(prefix="vt-bench-train-"))
            root = tmp / "ds"
            if progress:
                progress(f"collecting a temporary dataset: {episodes} episodes x {max_steps} steps, {image_size} px")
            collect(CollectConfig(policy="mixed", pegs=("square", "round", "hexagon"), episodes=episodes, seed=seed,
                                  max_steps=max_steps, image_size=image_size), root, workers=2)
        else:
            root = _dataset_path(dataset)[0]
        model = bench_model(batch_size, image_size, steps, repeats, progress)
        loader = bench_loader(root, batch_size, steps, repeats, seed, progress)
        return {"command": "bench train", "model": model, "loader": loader, "dataset": str(dataset or "temporary"),
                "threads": torch.get_num_threads()}
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
