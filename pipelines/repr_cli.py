"""`vt train-repr` and `vt eval-repr`: the self-supervised vision-and-touch representation.

Wired into pipelines/cli.py with ``register(subparsers, common)``. Each command prints a short summary and
returns a dict that the caller prints as the last JSON line with --json. Bad input (an unknown modality or
fusion, a non-positive number, a dataset lacking a modality or label, a config that differs from the
checkpoint being resumed, an output folder that holds a checkpoint already) raises ValueError before any
training starts.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

from pipelines.argtypes import positive_float, positive_int

TRAIN_DESCRIPTION = """\
Train the multimodal representation of Lee et al. (ICRA 2019) - RGB, depth, F/T and proprioception encoders
fused into z, learned from optical flow, contact, alignment and end-effector prediction - on a vt dataset.

Episodes are split into train / validation (--val-fraction, by episode, never by frame); inputs are
normalized with train-split statistics. After each epoch DIR gets model.safetensors, optimizer.pt,
checkpoint.json (config, normalization, code version, dataset reference and content hash, split, metrics),
metrics.jsonl, loss_curves.png, flow_examples.png and README.md (the model card). --resume continues DIR up
to --epochs with the same settings, exactly as if it had not stopped.

Data parallel: --nproc N starts N CPU processes (gloo), or launch with
  torchrun --nproc-per-node N -m pipelines.cli train-repr ...
(gloo on CPU, nccl with --device cuda); the global batch is --batch-size either way.

examples:
  vt train-repr --dataset peg-mixed@v1 --out runs/repr-v1 --epochs 20
  vt train-repr --dataset peg-mixed@v1 --out runs/vision-only --modalities rgb,depth --fusion concat"""

EVAL_DESCRIPTION = """\
Evaluate a trained representation on held-out frames: the checkpoint's validation episodes when DATASET is
the one it was trained on (same content hash), else every episode of DATASET. Prints flow endpoint error
next to the zero-flow baseline, contact-next accuracy and F1 next to the majority baseline, alignment
accuracy on aligned and misaligned pairs, and end-effector error; writes them to MODEL/eval.json (and the
model card) unless --no-write.

example:
  vt eval-repr --model runs/repr-v1 --dataset peg-mixed@v1 --json"""


def _modalities(text: str) -> tuple[str, ...]:
    from vtmodels.names import MODALITIES

    parts = tuple(p.strip() for p in str(text).split(",") if p.strip())
    if not parts:
        raise ValueError(f"--modalities: give a comma-separated list of {', '.join(MODALITIES)}")
    unknown = [p for p in parts if p not in MODALITIES]
    if unknown:
        raise ValueError(f"--modalities: unknown {', '.join(unknown)}; choose from {', '.join(MODALITIES)}")
    return parts




def _rank() -> int:
    return int(os.environ.get("RANK", "0"))


def cmd_train_repr(args) -> dict[str, Any]:
    from vtmodels.model import FUSIONS, ModelConfig
    from vtmodels.train import TrainConfig, dataset_image_size, init_distributed_from_env, train, \
        train_multiprocess

    if args.fusion not in FUSIONS:
        raise ValueError(f"--fusion: unknown {args.fusion!r}; choose from {', '.join(FUSIONS)}")
    if _rank() > 0:  # torchrun: only rank 0 talks
        args.quiet, args.json = True, False
    image_size = args.image_size or dataset_image_size(args.dataset)
    model = ModelConfig(modalities=_modalities(args.modalities), fusion=args.fusion, z_dim=args.z_dim,
                        image_size=image_size, hole_weight=args.hole_weight, touch_weight=args.touch_weight,
                        image_keypoints=args.image_keypoints, coord_channels=args.coord_channels,
                        hole_frame=args.hole_frame)
    config = TrainConfig(model=model, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                         val_fraction=args.val_fraction, block_episodes=args.block_episodes,
                         num_workers=args.num_workers)
    kwargs = dict(resume=args.resume, progress=not args.quiet, cache_mb=args.cache_mb, device=args.device)
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        if args.nproc > 1:
            raise ValueError("--nproc cannot be combined with torchrun (it already started the processes)")
        init_distributed_from_env(args.device)
        result = train(args.dataset, args.out, config, **kwargs)
    else:
        result = train_multiprocess(args.dataset, args.out, config, args.nproc, **kwargs)
    metrics = result["metrics"] or {}
    shown = ", ".join(f"{k} {metrics[k]:.4f}" for k in ("train_total", "val_total") if k in metrics)
    if not args.quiet or _rank() == 0:
        print(f"trained {result['epochs_completed']}/{config.epochs} epochs on {result['dataset']['path']} "
              f"({result['dataset']['immutable_id']}): {shown or 'no metrics'}")
        print(f"checkpoint in {result['out_dir']}")
    return {"command": "train-repr", "out": result["out_dir"], "epochs_completed": result["epochs_completed"],
            "metrics": metrics, "files": result["files"], "dataset": args.dataset,
            "dataset_path": result["dataset"]["path"], "immutable_id": result["dataset"]["immutable_id"],
            "split": result["split"], "image_size": image_size, "world_size": result.get("world_size", 1)}


def cmd_eval_repr(args) -> dict[str, Any]:
    from vtmodels.evaluate import evaluate, write_eval

    result = evaluate(args.model, args.dataset, batch_size=args.batch_size, progress=not args.quiet,
                      max_frames=args.max_frames)
    print(f"{result['frames']} frames of {result['dataset']} ({result['episodes']})")
    if "flow_epe_px" in result:
        print(f"flow EPE        {result['flow_epe_px']:.3f} px   zero-flow {result['flow_zero_epe_px']:.3f} px  "
              f"(ratio {result['flow_epe_ratio']:.2f})")
    print(f"contact-next    accuracy {result['contact_accuracy']:.3f}  F1 {result['contact_f1']:.3f}   "
          f"majority {result['contact_majority_accuracy']:.3f} / F1 {result['contact_majority_f1']:.3f}")
    if "align_accuracy" in result:
        print(f"alignment       accuracy {result['align_accuracy']:.3f}  (aligned "
              f"{result['align_accuracy_aligned']:.3f}, misaligned {result['align_accuracy_misaligned']:.3f})")
    print(f"end effector    {result['ee_error_mm']:.2f} mm   no-motion {result['ee_no_motion_error_mm']:.2f} mm")
    for name in ("touch", "hole"):
        if f"{name}_xy_error_mm" in result:
            print(f"{name + ' offset':<15} {result[f'{name}_error_mm']:.1f} mm (horizontal "
                  f"{result[f'{name}_xy_error_mm']:.1f})   best constant {result[f'{name}_mean_baseline_mm']:.1f} mm "
                  f"(horizontal {result[f'{name}_xy_mean_baseline_mm']:.1f}), {result[f'{name}_frames']} frames")
    if not args.no_write:
        result["written"] = str(write_eval(args.model, result))
    result["command"] = "eval-repr"
    return result


def register(subparsers, common: argparse.ArgumentParser) -> None:
    """Add the `train-repr` and `eval-repr` subcommands to the `vt` parser."""
    from vtmodels.names import DEFAULT_MODALITIES, FUSIONS, HOLE_FRAMES, MODALITIES

    p = subparsers.add_parser("train-repr", parents=[common], formatter_class=argparse.RawDescriptionHelpFormatter,
                              description=TRAIN_DESCRIPTION, help="train the self-supervised multimodal representation")
    p.add_argument("--dataset", required=True, metavar="REF",
                   help="a vt dataset directory or NAME@VERSION in the local store (`vt pull` Hub datasets first)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder for the checkpoint and metrics")
    p.add_argument("--modalities", default=",".join(DEFAULT_MODALITIES),
                   help=f"comma-separated subset of {','.join(MODALITIES)} (default: {','.join(DEFAULT_MODALITIES)}, "
                        f"the paper's; tactile needs a dataset collected with --tactile)")
    p.add_argument("--fusion", default="poe", help=f"one of {', '.join(FUSIONS)} (default: poe)")
    p.add_argument("--epochs", type=positive_int, default=20, help="epochs in all, also when resuming (default: 20)")
    p.add_argument("--batch-size", type=positive_int, default=64, help="global batch (default: 64)")
    p.add_argument("--image-size", type=positive_int, default=None,
                   help="model input pixels; images are resized when the dataset's differ (default: the dataset's)")
    p.add_argument("--lr", type=positive_float, default=1e-4, help="Adam learning rate (default: 1e-4)")
    p.add_argument("--z-dim", type=positive_int, default=128, help="representation size (default: 128)")
    p.add_argument("--hole-weight", type=float, default=0.0,
                   help="vt's hindsight hole target (0: off, the paper's objectives): a head on z predicts where the "
                        "robot's own insertion of the episode ended, relative to the tip (episodes that reach the "
                        "hole's floor; collect with --policy explore for many); e.g. 1.0")
    p.add_argument("--touch-weight", type=float, default=0.0,
                   help="vt's hindsight touch target (0: off): where the tip will first be in contact, from now")
    p.add_argument("--image-keypoints", type=int, default=0, metavar="K",
                   help="K spatial-softmax feature points in the RGB and depth encoders (0: the paper's encoder)")
    p.add_argument("--coord-channels", action="store_true",
                   help="two coordinate input channels for the RGB and depth encoders (CoordConv)")
    p.add_argument("--hole-frame", choices=HOLE_FRAMES, default="tip",
                   help="with --hole-weight: the hole head predicts the offset from the tip (tip, default) or where "
                        "the hole is in the world, the tip's own position then subtracted (world)")
    p.add_argument("--val-fraction", type=float, default=0.2, help="episodes held out (default: 0.2)")
    p.add_argument("--block-episodes", type=positive_int, default=16,
                   help="episodes shuffled together into batches (default: 16)")
    p.add_argument("--seed", type=int, default=1234, help="default: 1234")
    p.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    p.add_argument("--nproc", type=positive_int, default=1, help="data-parallel CPU processes (default: 1)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or auto (default: cpu)")
    p.add_argument("--num-workers", type=int, default=0,
                   help="DataLoader processes per rank (default: 0 = a loader thread; right for few cores)")
    p.add_argument("--cache-mb", type=positive_float, default=None,
                   help="decoded episodes kept in memory per process (default: half the available memory)")
    p.set_defaults(func=cmd_train_repr)

    e = subparsers.add_parser("eval-repr", parents=[common], formatter_class=argparse.RawDescriptionHelpFormatter,
                              description=EVAL_DESCRIPTION, help="evaluate a representation on held-out frames")
    e.add_argument("--model", required=True, metavar="DIR", help="a checkpoint folder written by train-repr")
    e.add_argument("--dataset", required=True, metavar="REF", help="a vt dataset directory or NAME@VERSION")
    e.add_argument("--batch-size", type=positive_int, default=64)
    e.add_argument("--max-frames", type=positive_int, default=None, help="evaluate at most this many frames")
    e.add_argument("--no-write", action="store_true", help="do not write MODEL/eval.json")
    e.set_defaults(func=cmd_eval_repr)


def cmd_bench_train(args) -> dict[str, Any]:
    import sys

    from vtmodels.bench import bench_train

    quiet = getattr(args, "quiet", False)
    result = bench_train(args.dataset, batch_size=args.batch_size, image_size=args.image_size, steps=args.steps,
                         repeats=args.repeats, episodes=args.episodes, max_steps=args.max_steps,
                         progress=None if quiet else (lambda m: print(m, file=sys.stderr)),
                         device=getattr(args, "device", "cpu"))
    m, lo = result["model"], result["loader"]
    sps, vs, fl, gf = m["samples_per_s"], m["vs_reference"], m["mflop_per_sample"], m["gflop_per_s"]
    print(f"training step on {m.get('device', 'cpu')}, batch {m['batch_size']}, {m['image_size']} px, {m['threads']} threads "
          f"(medians of {m['repeats']} alternating runs x {m['steps']} steps):")
    print(f"  reference (released layers, NCHW)  {sps['reference']:7.1f} samples/s  {gf['reference']:6.1f} GFLOP/s")
    print(f"  vt, PyTorch default (NCHW)         {sps['vt_default_nchw']:7.1f} samples/s  "
          f"{gf['vt_default_nchw']:6.1f} GFLOP/s  ({vs['vt_default_nchw']:.2f}x reference)")
    print(f"  vt (channels_last)                 {sps['vt_channels_last']:7.1f} samples/s  "
          f"{gf['vt_channels_last']:6.1f} GFLOP/s  ({vs['vt_channels_last']:.2f}x reference, "
          f"{m['channels_last_vs_default']:.2f}x vt default)")
    for name in ("reference", "vt"):
        print(f"  {name + ':':10} {m['parameters'][name]:,} parameters, {fl[name]['forward']:.1f} MFLOP a sample "
              f"forward, {fl[name]['forward_backward']:.1f} forward + backward; bound "
              f"{m['bound_samples_per_s'][name]:.0f} samples/s at this machine's {m['matmul_gflop_per_s']:.0f} "
              f"GFLOP/s dense matmul")
    ls = lo["samples_per_s"]
    print(f"training with vt's loader on {lo['dataset']} ({lo['frames']} frames, {lo['image_size']} px, "
          f"batch {lo['batch_size']}):")
    print(f"  batches held in memory   {ls['memory']:7.1f} samples/s")
    print(f"  vt loader (cached)       {ls['loader']:7.1f} samples/s  ({lo['loader_over_memory']:.3f} of memory, "
          f"{lo['slowdown_percent']:+.1f} % slower)")
    print(f"  vt loader (cold cache)   {lo['cold_loader_samples_per_s']:7.1f} samples/s  (first epoch: decoding)")
    return result


BENCH_TRAIN_DESCRIPTION = """\
Training samples/s at --batch-size and --image-size, three variants timed side by side on one
fixed batch with the same threads, runs alternating, medians reported: a reference model built
layer for layer like the authors' released one (vtmodels/reference.py: 1,435,256 parameters
at 128 px, its losses, Adam; PyTorch's default layout, NCHW eager), vt's full model in that
layout, and vt's model in its own layout (channels_last). Then training with vt's loader
against the same batches held in memory. Without --dataset a temporary dataset is collected.

--json, key "model": samples_per_s and runs (every run) per variant (reference, vt_default_nchw,
vt_channels_last); vs_reference (each vt variant's median / the reference's);
channels_last_vs_default; parameters (reference, vt); mflop_per_sample (reference, vt: forward,
forward_backward; convolutions and matrix products counted by FlopCounterMode); gflop_per_s per
variant (samples/s x forward_backward); matmul_gflop_per_s (this machine's dense fp32 rate, same
run) and bound_samples_per_s (that rate / forward_backward, per model). Key "loader":
samples_per_s (memory, loader), runs, cold_loader_samples_per_s, loader_over_memory,
slowdown_percent.
"""


def add_bench_train(bench_subparsers, common: argparse.ArgumentParser) -> None:
    b = bench_subparsers.add_parser(
        "train", parents=[common],
        help="representation-training samples/s: vt's model beside the released layers; loader vs memory",
        formatter_class=argparse.RawDescriptionHelpFormatter, description=BENCH_TRAIN_DESCRIPTION)
    b.add_argument("--dataset", default=None, metavar="REF", help="a vt dataset directory or NAME@VERSION")
    b.add_argument("--batch-size", type=positive_int, default=64)
    b.add_argument("--image-size", type=positive_int, default=128)
    b.add_argument("--steps", type=positive_int, default=8, help="training steps per run (default: 8)")
    b.add_argument("--repeats", type=positive_int, default=3, help="alternating runs per variant (default: 3)")
    b.add_argument("--episodes", type=positive_int, default=6, help="temporary dataset: episodes (default: 6)")
    b.add_argument("--max-steps", type=positive_int, default=120,
                   help="temporary dataset: steps per episode (default: 120)")
    b.add_argument("--device", default="cpu", metavar="DEVICE",
                   help="cpu (default), cuda, cuda:N or auto: where the models train (the batches start on the "
                        "host each step, as from a loader); vt bench gpu times both side by side")
    b.set_defaults(func=cmd_bench_train)
