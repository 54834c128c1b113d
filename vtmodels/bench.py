"""`vt bench train`: representation-training samples/s, measured side by side in one run.

1. model: three training loops on one fixed in-memory batch, at the same ``batch_size``, ``image_size``
   and thread count, alternating (reference, vt default, vt channels_last, reference, ...):

   * ``reference``: :class:`vtmodels.reference.ReferenceModel`, the released model built layer for layer
     (1,435,256 parameters at 128 px), its losses and Adam, in PyTorch's default layout (NCHW, eager) -
     what a plain port of the released code runs;
   * ``vt_default_nchw``: vt's full model (all four modalities, PoE, every head and loss) in that layout;
   * ``vt_channels_last``: vt's model in vt's trainer layout (channels_last, the same computation).

   Reported: per-run and median samples/s, the ratios vt / reference, FLOPs per sample of both models
   (forward, and forward + backward, counted by :func:`count_flops`), the GFLOP/s each variant achieves,
   and the bound: the dense fp32 matmul rate of this machine measured in the same run, and the samples/s
   each model would reach if all its FLOPs ran at that rate.
2. loader: training steps with batches from vt's loader (TrainingSamples, episode-block shuffled global
   batches assembled in the trainer's background thread, decoded episodes cached) against the same
   batches held in memory, through the trainer's own step. "cold" repeats the loader run from an empty
   cache (what the first epoch pays for decoding).

Runs alternate and medians are reported, so drift on a shared machine hits every variant alike.

``device`` (default cpu; cuda on a GPU machine): where the models train. The batches start on the host, as a
loader gives them, and every step moves them there (the loss read back each step synchronizes the device);
the dense bound is the device's own matmul rate. ``vt bench gpu`` runs this on both devices side by side.
"""

from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import torch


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

    def __init__(self, config, channels_last: bool, stats: dict | None = None, seed: int = 0,
                 device: str | torch.device = "cpu"):
        from vtmodels.model import MultimodalModel

        torch.manual_seed(seed)
        self.config = config
        self.channels_last = channels_last
        self.device = torch.device(device)
        self.model = MultimodalModel(config).to(self.device)
        if channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.model.train()
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=1e-4)
        self.stats = stats or _identity_stats(config)

    def step(self, raw: dict) -> float:
        from vtmodels.losses import compute_losses
        from vtmodels.train import prepare_batch

        batch = prepare_batch(raw, self.stats, self.config, self.device, channels_last=self.channels_last)
        terms = compute_losses(self.model(batch), batch, self.config)
        self.optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        self.optimizer.step()
        return float(terms["total"].detach())


def _timed_steps(trainer, batches) -> tuple[float, int]:
    started = time.perf_counter()
    n = 0
    for raw in batches:
        trainer.step(raw)
        n += int(raw["contact_next"].shape[0])
    return time.perf_counter() - started, n


def count_flops(run: Callable[[], torch.Tensor | None]) -> int:
    """FLOPs of the convolutions (transposed too) and matrix products executed by ``run()``.

    Counted by torch.utils.flop_counter.FlopCounterMode: 2 FLOPs per multiply-accumulate; a backward pass
    inside ``run`` is counted too (the gradients it really computes: none for an input that needs none).
    Element-wise work (activations, biases, losses, the optimizer) is not counted - it is a few % of the
    convolutions here.
    """
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        run()
    return int(counter.get_total_flops())


def model_flops_per_sample(image_size: int, batch_size: int = 2) -> dict[str, dict[str, float]]:
    """MFLOP per sample, forward and forward + backward of the training loss, of the reference and vt's model.

    Counted on a batch of ``batch_size`` (even: half the reference's rows are its unpaired samples) and
    divided by it; layout does not change the count. vt's forward includes the misaligned pair (its F/T and
    proprio encoders run twice per row); the reference runs each row once, as the released trainer did.
    """
    from vtmodels.losses import compute_losses
    from vtmodels.model import ModelConfig, MultimodalModel
    from vtmodels.reference import ReferenceModel, reference_batch, reference_losses
    from vtmodels.train import prepare_batch

    raw = synthetic_batch(batch_size, image_size)
    config = ModelConfig(image_size=image_size)
    vt_model = MultimodalModel(config).train()
    vt_batch = prepare_batch(raw, _identity_stats(config), config, channels_last=False)
    ref_model = ReferenceModel(image_size).train()
    ref_batch = reference_batch(raw)

    def counts(forward, loss) -> dict[str, float]:
        fwd = count_flops(forward)
        both = count_flops(lambda: loss(forward()).backward())
        return {"forward": fwd / batch_size / 1e6, "forward_backward": both / batch_size / 1e6}

    return {"reference": counts(lambda: ref_model(ref_batch), lambda o: reference_losses(o, ref_batch)["total"]),
            "vt": counts(lambda: vt_model(vt_batch), lambda o: compute_losses(o, vt_batch, config)["total"])}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def matmul_gflop_per_s(size: int = 1024, repeats: int = 5, device: str | torch.device = "cpu") -> float:
    """The best fp32 rate of a size x size matmul at the current thread count (on a GPU: of the device; TF32
    as torch is set): the machine's dense bound."""
    device = torch.device(device)
    if device.type == "cuda":
        size = max(size, 4096)  # a 1024 matmul is launch-bound on a GPU
    g = torch.Generator().manual_seed(0)
    a, b = (torch.randn(size, size, generator=g).to(device) for _ in range(2))
    a @ b  # warm-up
    _sync(device)
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        a @ b
        _sync(device)
        best = min(best, time.perf_counter() - started)
    return 2 * size ** 3 / best / 1e9


MODEL_VARIANTS = ("reference", "vt_default_nchw", "vt_channels_last")


def bench_device(device: str | None) -> torch.device:
    """The device a benchmark runs on: cpu, cuda, cuda:N or auto (cuda when there is one); a clear error when
    CUDA is asked for and not there."""
    from vtmodels.train import _device

    return _device(device or "cpu")


def device_name(device: torch.device) -> str:
    """The GPU's name for a CUDA device, "cpu" otherwise (what the benchmarks record)."""
    return torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"


def bench_model(batch_size: int = 64, image_size: int = 128, steps: int = 8, repeats: int = 3,
                progress: Callable[[str], None] | None = None, device: str | None = "cpu") -> dict[str, Any]:
    """Time the reference model and vt's model in both layouts side by side (see the module docstring).

    Keys: ``samples_per_s`` (medians) and ``runs`` (every run's rate) per variant; ``vs_reference``: each vt
    variant's median over the reference's; ``channels_last_vs_default``; ``parameters`` per model;
    ``mflop_per_sample`` per model (``forward``, ``forward_backward``); ``gflop_per_s`` per variant
    (median samples/s x forward + backward FLOPs); ``matmul_gflop_per_s`` (this machine's dense fp32 rate,
    best of 5, same threads) and ``bound_samples_per_s`` per model (that rate / forward + backward FLOPs).
    """
    from vtmodels.model import ModelConfig
    from vtmodels.reference import ReferenceTrainer

    dev = bench_device(device)
    config = ModelConfig(image_size=image_size)
    raw = synthetic_batch(batch_size, image_size)
    trainers = {"reference": ReferenceTrainer(image_size, device=dev),
                "vt_default_nchw": _Trainer(config, channels_last=False, device=dev),
                "vt_channels_last": _Trainer(config, channels_last=True, device=dev)}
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
    flops = model_flops_per_sample(image_size)
    model_of = {"reference": "reference", "vt_default_nchw": "vt", "vt_channels_last": "vt"}
    matmul = matmul_gflop_per_s(device=dev)
    return {"batch_size": batch_size, "image_size": image_size, "steps": steps, "repeats": repeats,
            "threads": torch.get_num_threads(), "device": str(dev),
            "device_name": device_name(dev),
            "parameters": {"reference": sum(p.numel() for p in trainers["reference"].model.parameters()),
                           "vt": sum(p.numel() for p in trainers["vt_channels_last"].model.parameters())},
            "samples_per_s": med, "runs": rates,
            "vs_reference": {k: med[k] / med["reference"] for k in ("vt_default_nchw", "vt_channels_last")},
            "channels_last_vs_default": med["vt_channels_last"] / med["vt_default_nchw"],
            "mflop_per_sample": flops,
            "gflop_per_s": {k: med[k] * flops[model_of[k]]["forward_backward"] / 1e3 for k in med},
            "matmul_gflop_per_s": matmul,
            "bound_samples_per_s": {m: matmul * 1e3 / f["forward_backward"] for m, f in flops.items()}}


def bench_loader(root: Path, batch_size: int = 64, steps: int = 8, repeats: int = 3, seed: int = 0,
                 progress: Callable[[str], None] | None = None, device: str | None = "cpu") -> dict[str, Any]:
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
    dev = bench_device(device)
    trainer = _Trainer(config, channels_last=dev.type == "cpu", stats=stats, device=dev)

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
            "device": str(dev),
            "steps": len(batches), "repeats": repeats, "samples_per_s": med, "runs": rates,
            "cold_loader_samples_per_s": cold_n / cold_seconds,
            "loader_over_memory": med["loader"] / med["memory"],
            "slowdown_percent": 100.0 * (1.0 - med["loader"] / med["memory"])}


def bench_train(dataset=None, *, batch_size: int = 64, image_size: int = 128, steps: int = 8, repeats: int = 3,
                episodes: int = 6, max_steps: int = 120, seed: int = 0,
                progress: Callable[[str], None] | None = None, device: str | None = "cpu") -> dict[str, Any]:
    """Both benchmarks; without `dataset` a temporary one is collected (episodes x max_steps at image_size)."""
    from vtmodels.train import _dataset_path

    bench_device(device)  # before anything is collected: a clear error when CUDA is not here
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
        model = bench_model(batch_size, image_size, steps, repeats, progress, device=device)
        loader = bench_loader(root, batch_size, steps, repeats, seed, progress, device=device)
        return {"command": "bench train", "model": model, "loader": loader, "dataset": str(dataset or "temporary"),
                "threads": torch.get_num_threads(), "device": model["device"]}
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
