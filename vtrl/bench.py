"""`vt bench policy`: the whole TRPO loop on the frozen encoder next to the bare env, side by side.

Both sides are built once (start-up is not timed) with the same number of environments in the same kind of
VecEnv (DummyVecEnv for one env or ``vec_env="dummy"``, else SubprocVecEnv), then timed alternately,
``repeats`` times each, after one untimed warm-up run each:

* bare env: the raw cell (dict observation, images rendered) stepped with random actions, no encoder, no
  policy - ``steps`` env steps;
* TRPO loop: one TRPO update of ``steps`` env steps (``n_steps = steps / envs``): rollout with the frozen
  encoder (or the privileged state) and the policy, then the update (policy step with conjugate gradient
  and line search, critic epochs).

Reported: medians of steps/s of each side, their ratio (TRPO loop / bare env), and the TRPO loop's split
into rollout steps/s and seconds per update, plus the encoder's own ms per observation (timed separately,
one at a time and, with several envs in a DummyVecEnv, in batches of half the envs as the training VecEnv
encodes them there).

``device`` (default cpu; cuda on a GPU machine): where the TRPO policy, its update and the in-process
encoder run (one env, or ``vec_env="dummy"``: the trainer's process encodes every observation there). The
subprocess layouts' workers encode on their own CPU cores whatever the device. :func:`bench_gpu` (``vt bench
gpu``) times both devices side by side, with representation training.
"""

from __future__ import annotations

import vtdata  # noqa: F401  (MUJOCO_GL before mujoco) - keep first

import statistics
import time
from typing import Any

import numpy as np


def _time_bare(venv, actions: np.ndarray, steps: int) -> float:
    n = venv.num_envs
    started = time.perf_counter()
    done = 0
    i = 0
    while done < steps:
        venv.step(actions[i % len(actions)])
        done += n
        i += 1
    return done / (time.perf_counter() - started)


def _batched_ms(features, observations: list, chunk: int) -> float:
    """ms per observation of the encoder on batches of `chunk` real observations (after 3 warm-up batches)."""
    groups = [[observations[(i + j) % len(observations)] for j in range(chunk)] for i in range(16)]
    for g in groups[:3]:
        features.batch(g)
    started = time.perf_counter()
    for g in groups:
        features.batch(g)
    return 1e3 * (time.perf_counter() - started) / (len(groups) * chunk)


def _bare_venv(options: dict, envs: int, vec_env: str):
    """`envs` bare cells (dict observations, images rendered) in the VecEnv kind `vec_env`."""
    import functools

    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from .policy import make_cell

    fns = [functools.partial(make_cell, options) for _ in range(envs)]
    if envs == 1 or vec_env == "dummy":
        return DummyVecEnv(fns)
    if vec_env == "grouped":
        from .vec_grouped import GroupedSubprocVecEnv, usable_cores

        return GroupedSubprocVecEnv(fns, workers=min(envs, usable_cores()))
    return SubprocVecEnv(fns, start_method="spawn")


def bare_layouts(envs: int, vec_env: str, cores: int) -> list[tuple[int, str]]:
    """The bare-env layouts timed for the fastest bare env this machine reaches: one env in this process, one
    subprocess env per core, two per core grouped per core, and the compared layout itself."""
    layouts = [(1, "dummy"), (cores, "subproc"), (2 * cores, "grouped"), (envs, "dummy" if envs == 1 else vec_env)]
    seen: list[tuple[int, str]] = []
    for n, kind in layouts:
        kind = "dummy" if n == 1 else kind
        if (n, kind) not in seen and not (kind == "grouped" and n < 2):
            seen.append((n, kind))
    return seen


def bench_policy(encoder=None, *, peg: str = "square", image_size: int | None = None, envs: int = 1,
                 steps: int = 512, repeats: int = 3, seed: int = 0, max_steps: int = 500,
                 threads: int = 1, vec_env: str = "subproc", fastest_bare: bool = True,
                 device: str = "cpu") -> dict[str, Any]:
    """The TRPO loop against the bare env in the same VecEnv (module docstring), and, with `fastest_bare`,
    against the fastest bare env this machine reaches (bare_layouts, each timed in this run)."""
    import torch
    from sb3_contrib import TRPO
    from stable_baselines3.common.callbacks import BaseCallback

    from vtmodels.bench import bench_device, device_name

    from .encoded_env import EncoderFeatures, make_features
    from .policy import PolicyConfig, make_cell, make_vec_env, resolve_encoder

    dev = bench_device(device)
    torch.set_num_threads(threads)
    enc_dir, _ = resolve_encoder(encoder)
    in_process = envs == 1 or vec_env == "dummy"  # the trainer's process encodes (on dev); else each worker, on CPU
    features = make_features(enc_dir, str(dev) if in_process else "cpu")
    if isinstance(features, EncoderFeatures):
        size = features.config.image_size
        if image_size is not None and image_size != size:
            raise ValueError(f"--image-size {image_size} differs from the encoder's {size} px: leave it out or use "
                             f"{size}")
        image_size = size
    image_size = image_size or 128
    steps = max(steps, 2 * envs)
    config = PolicyConfig(peg=peg, episodes=1, seed=seed, envs=envs, max_steps=max_steps, image_size=image_size,
                          steps_per_update=steps, batch_size=min(128, steps), threads=threads, eval_episodes=0,
                          vec_env=vec_env, device=str(dev))
    from .policy import with_encoder_sensors

    config = with_encoder_sensors(config, features)
    options = config.cell_options()
    probe = make_cell(options)
    features.check(probe.observation_space, "the cell")

    # encoder alone, on real observations
    obs, _ = probe.reset(seed=seed)
    observations = [obs]
    for _ in range(15):
        obs, *_ = probe.step(np.zeros(3))
        observations.append(obs)
    info = probe._info(contact=False)
    for o in observations[:3]:
        features(o, info)
    started = time.perf_counter()
    for o in observations:
        features(o, info)
    features_ms = 1e3 * (time.perf_counter() - started) / len(observations)
    batched_ms = None
    chunk = -(-envs // 2)  # EncodedDummyVecEnv encodes the envs in two halves
    if isinstance(features, EncoderFeatures) and chunk > 1 and vec_env == "dummy":
        batched_ms = _batched_ms(features, observations, chunk)

    flops = fast_ms = matmul = None
    if isinstance(features, EncoderFeatures):  # the encoder's FLOPs per observation and this core's dense rate
        from vtmodels.bench import count_flops, matmul_gflop_per_s

        from .encoded_env import as_encoder_batches

        one = as_encoder_batches(observations[:1], features.modalities)
        traced = features.encoder.traced
        features.encoder.traced = False
        with torch.no_grad():
            flops = count_flops(lambda: features.encoder(one))
        features.encoder.traced = traced
        matmul = matmul_gflop_per_s(device=dev if in_process else "cpu")
        fast_ms = 1e3 * flops / (matmul * 1e9)
    if vec_env == "grouped" and isinstance(features, EncoderFeatures) and envs > 1:
        from .vec_grouped import usable_cores

        chunk = -(-envs // min(envs, usable_cores()))  # a worker's batch
        batched_ms = _batched_ms(features, observations, chunk)
    probe.close()

    bare = _bare_venv(options, envs, vec_env)
    train_venv = make_vec_env(options, features, config, [0] * envs, enc_dir)
    try:
        bare.seed(seed)
        bare.reset()
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-1, 1, (256, envs, 3)) * probe.config.max_displacement
        from .vec_grouped import GroupedSubprocVecEnv, worker_acting

        algorithm = worker_acting(TRPO) if isinstance(train_venv, GroupedSubprocVecEnv) else TRPO  # as training
        model = algorithm("MlpPolicy", train_venv, n_steps=config.n_steps, batch_size=config.batch_size,
                     policy_kwargs=dict(net_arch=dict(pi=list(config.net_arch), vf=list(config.net_arch)),
                                        log_std_init=config.log_std_init), seed=seed, device=str(dev), verbose=0)
        marks: dict[str, float] = {}

        class Marks(BaseCallback):
            def _on_rollout_start(self) -> None:
                marks["rollout_start"] = time.perf_counter()

            def _on_rollout_end(self) -> None:
                marks["rollout_end"] = time.perf_counter()

            def _on_step(self) -> bool:
                return True

        callback = Marks()

        def run_trpo() -> tuple[float, float, float]:
            before = model.num_timesteps
            started = time.perf_counter()
            model.learn(total_timesteps=1, callback=callback, reset_num_timesteps=False, log_interval=None)
            end = time.perf_counter()
            n = model.num_timesteps - before
            rollout = marks["rollout_end"] - marks["rollout_start"]
            return n / (end - started), n / rollout, end - marks["rollout_end"]

        _time_bare(bare, actions, steps)  # warm-up
        run_trpo()
        bare_rates, loop_rates, rollout_rates, update_s = [], [], [], []
        for _ in range(repeats):
            bare_rates.append(_time_bare(bare, actions, steps))
            loop, rollout, update = run_trpo()
            loop_rates.append(loop)
            rollout_rates.append(rollout)
            update_s.append(update)
    finally:
        bare.close()
        train_venv.close()
    env_rate = statistics.median(bare_rates)
    loop_rate = statistics.median(loop_rates)
    layout = (envs, "dummy" if envs == 1 else vec_env)
    bare_by_layout = {f"{layout[0]} {layout[1]}": env_rate}
    if fastest_bare:
        from .vec_grouped import usable_cores

        for n, kind in bare_layouts(envs, vec_env, usable_cores()):
            if (n, kind) == layout:
                continue
            venv = _bare_venv(options, n, kind)
            try:
                venv.seed(seed)
                venv.reset()
                acts = rng.uniform(-1, 1, (256, n, 3)) * probe.config.max_displacement
                _time_bare(venv, acts, steps)  # warm-up
                bare_by_layout[f"{n} {kind}"] = statistics.median(_time_bare(venv, acts, steps)
                                                                  for _ in range(repeats))
            finally:
                venv.close()
    fastest = max(bare_by_layout, key=bare_by_layout.get)
    return {
        "peg": peg,
        "image_size": image_size,
        "envs": envs,
        "steps_per_run": int(config.n_steps * envs),
        "repeats": repeats,
        "threads": threads,
        "device": str(dev),
        "device_name": device_name(dev),
        "encoder_device": (str(dev) if in_process else "cpu (each worker)") if enc_dir is not None else None,
        "vec_env": "dummy" if envs == 1 else vec_env,
        "observation": features.describe() if hasattr(features, "describe") else {"kind": features.kind},
        "encoder": str(enc_dir) if enc_dir is not None else None,
        "env_steps_per_s": env_rate,
        "trpo_steps_per_s": loop_rate,
        "ratio": loop_rate / env_rate,
        "rollout_steps_per_s": statistics.median(rollout_rates),
        "update_seconds": statistics.median(update_s),
        "features_ms_per_obs": features_ms,
        "features_ms_per_obs_batched": batched_ms,
        "features_batch": chunk if batched_ms is not None else 1,
        "encoder_mflop_per_obs": flops / 1e6 if flops is not None else None,
        "matmul_gflop_per_s": matmul,
        "encoder_ms_per_obs_at_matmul_rate": fast_ms,
        "bare_steps_per_s_by_layout": bare_by_layout,
        "fastest_bare_layout": fastest,
        "fastest_bare_steps_per_s": bare_by_layout[fastest],
        "ratio_to_fastest_bare": loop_rate / bare_by_layout[fastest],
        "target_ratio_to_fastest_bare": 0.7,
        "runs": {"env_steps_per_s": bare_rates, "trpo_steps_per_s": loop_rates,
                 "rollout_steps_per_s": rollout_rates, "update_seconds": update_s},
        "target_ratio": 0.75,
    }


def bench_gpu(encoder=None, *, devices: tuple[str, ...] = ("cpu", "cuda"), batch_size: int = 64,
              image_size: int = 128, steps: int = 8, repeats: int = 3, policy_steps: int = 1024, envs: int = 8,
              max_steps: int = 200, threads: int | None = None, cpu_layout: tuple[int, str] | None = None,
              progress=None) -> dict[str, Any]:
    """Representation-training samples/s and TRPO-loop steps/s on each of `devices`, side by side in one run
    (issue 15's GPU script: ``vt bench gpu``), with the ratios to the first device (the CPU).

    * training: :func:`vtmodels.bench.bench_model` on each device (the reference model and vt's, the same batch,
      resolution and losses; the batch moves from the host each step);
    * the TRPO loop: :func:`bench_policy` on each device with `envs` envs in one process (vec_env "dummy": the
      trainer's process encodes every observation, on the device, and runs the policy and its update there),
      and once more on the CPU in `cpu_layout` (default: two envs per core, "grouped"), the CPU's fastest
      layout, so the GPU's loop is set beside the best this machine's cores do without it.

    Without `encoder` the TRPO loop runs on a representation trained here for one epoch on a small dataset
    collected here (its weights do not change the encoder's cost). `threads`: torch threads for the CPU sides
    (default: all usable cores)."""
    import os
    import shutil
    import tempfile
    from pathlib import Path

    import torch

    from vtmodels.bench import bench_device, bench_model

    from .vec_grouped import usable_cores

    if any(str(d).startswith("cuda") for d in devices) and not torch.cuda.is_available():
        raise ValueError("vt bench gpu times a GPU beside the CPU, and CUDA is not available here: run it on a "
                         "machine with an NVIDIA GPU and CUDA-enabled torch (no GPU figure is measured on this one)")
    devs = [bench_device(d) for d in devices]  # a clear error before anything runs
    cores = usable_cores()
    threads = threads or cores
    torch.set_num_threads(threads)
    say = progress or (lambda _m: None)
    out: dict[str, Any] = {"command": "bench gpu", "devices": [str(d) for d in devs], "threads": threads,
                           "cores": cores, "batch_size": batch_size, "image_size": image_size}
    out["training"] = {}
    for d in devs:
        say(f"representation training on {d}")
        out["training"][str(d)] = bench_model(batch_size, image_size, steps, repeats, device=str(d))
    tmp = None
    try:
        if encoder is None:
            from vtdata.collect import CollectConfig, collect
            from vtmodels.model import ModelConfig
            from vtmodels.train import TrainConfig, train

            tmp = Path(tempfile.mkdtemp(prefix="vt-bench-gpu-"))
            say(f"collecting a small dataset ({image_size} px) and training an encoder on it for one epoch")
            collect(CollectConfig(policy="mixed", pegs=("square",), episodes=4, seed=0, max_steps=60,
                                  image_size=image_size), tmp / "ds", workers=min(2, cores))
            train(tmp / "ds", tmp / "enc", TrainConfig(model=ModelConfig(image_size=image_size), epochs=1,
                                                       batch_size=32), progress=False, device=str(devs[-1]))
            encoder = tmp / "enc"
        out["encoder"] = "trained here for one epoch" if tmp is not None else str(encoder)
        loops = {}
        for d in devs:
            say(f"TRPO loop on {d}: {envs} envs in one process")
            loops[f"{d} {envs} dummy"] = bench_policy(str(encoder), envs=envs, vec_env="dummy", steps=policy_steps,
                                                     repeats=repeats, max_steps=max_steps, threads=threads,
                                                     device=str(d), fastest_bare=False)
        n, kind = cpu_layout or (2 * cores, "grouped")
        say(f"TRPO loop on cpu: {n} envs, {kind}")
        loops[f"cpu {n} {kind}"] = bench_policy(str(encoder), envs=n, vec_env=kind, steps=max(policy_steps, 2 * n),
                                                repeats=repeats, max_steps=max_steps, threads=1, device="cpu",
                                                fastest_bare=False)
        out["policy_loop"] = loops
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        torch.set_num_threads(threads)
    base = str(devs[0])
    t0 = out["training"][base]["samples_per_s"]
    out["training_vs_first"] = {str(d): {k: out["training"][str(d)]["samples_per_s"][k] / t0[k] for k in t0}
                                for d in devs}
    first = f"{base} {envs} dummy"
    out["policy_loop_vs_first"] = {k: v["trpo_steps_per_s"] / loops[first]["trpo_steps_per_s"]
                                   for k, v in loops.items()}
    out["host"] = {"cpu_count": os.cpu_count(),
                   "gpu": next((out["training"][str(d)]["device_name"] for d in devs if d.type == "cuda"), None)}
    return out
