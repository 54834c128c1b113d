"""Evaluation with the paper's metrics: completed / inserted / touched / failed, and reward % of the maximum.

Episode i of an evaluation with seed S is seeded from (S, i) alone: the box
position and start pose of episode i are the same for every peg and policy,
and an evaluation split over worker processes gives the same counts as one
process.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from vtdata.cell.reward import OUTCOME_LABELS, reward_percent
from vtdata.seeding import episode_seeds


@dataclass(frozen=True)
class EpisodeResult:
    peg: str
    episode: int
    outcome: str
    steps: int
    episode_return: float
    reward_percent: float
    sim_fault: str


def run_episode(env, policy, seed: int, episode: int,
                on_observation: Callable[[dict], None] | None = None) -> EpisodeResult:
    """Roll out one episode of `policy` (reset(rng, info), act(obs, info)) in the unwrapped cell.

    `on_observation(obs)`, if given, sees every observation (the reset one, then one per step)."""
    env_seed, rng = episode_seeds(seed, episode)
    obs, info = env.reset(seed=env_seed)
    if on_observation is not None:
        on_observation(obs)
    policy.reset(rng, info)
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
        if on_observation is not None:
            on_observation(obs)
        steps += 1
        if terminated or truncated:
            break
    cfg = env.config
    return EpisodeResult(
        peg=cfg.peg,
        episode=episode,
        outcome=info["outcome"],
        steps=steps,
        episode_return=float(info["episode_return"]),
        reward_percent=reward_percent(info["episode_return"], steps, cfg.max_steps, info["completed"], cfg.reward),
        sim_fault=info["sim_fault"],
    )


def summarize(results: Iterable[EpisodeResult]) -> dict:
    """Counts per outcome, completion rate and mean reward % for one group of episodes."""
    results = list(results)
    n = len(results)
    summary = {label: sum(r.outcome == label for r in results) for label in OUTCOME_LABELS}
    summary.update(
        episodes=n,
        completion_rate=summary["completed"] / n if n else 0.0,
        reward_percent_mean=float(np.mean([r.reward_percent for r in results])) if n else 0.0,
        steps_mean=float(np.mean([r.steps for r in results])) if n else 0.0,
        sim_faults=sum(bool(r.sim_fault) for r in results),
    )
    return summary


# --- parallel rollouts ---------------------------------------------------------
_worker_envs: dict = {}


def _worker_episode(task) -> EpisodeResult:
    make_env, make_policy, peg, seed, episode = task
    key = (repr(make_env), peg)  # tasks arrive unpickled: compare by value, not identity
    if key not in _worker_envs:
        _worker_envs[key] = make_env(peg)
    env = _worker_envs[key]
    return run_episode(env, make_policy(env), seed, episode)


def rollouts(make_env: Callable, make_policy: Callable, pegs: list[str], episodes: int, seed: int,
             workers: int = 1, progress: Callable[[EpisodeResult], None] | None = None) -> list[EpisodeResult]:
    """Run `episodes` episodes per peg; make_env(peg) and make_policy(env) must be picklable."""
    tasks = [(make_env, make_policy, peg, seed, i) for peg in pegs for i in range(episodes)]
    results = []
    if workers <= 1:
        for task in tasks:
            results.append(_worker_episode(task))
            if progress:
                progress(results[-1])
    else:
        from vtdata.files import die_with_parent  # workers end with this process (kill -9 included)

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=die_with_parent,
                                 initargs=(os.getpid(),)) as pool:
            for result in pool.map(_worker_episode, tasks):
                results.append(result)
                if progress:
                    progress(result)
    return results


def results_table(by_peg: dict[str, dict]) -> str:
    """A plain-text table of summaries, one row per peg."""
    head = f"{'peg':<11} {'episodes':>8} {'completed':>9} {'inserted':>8} {'touched':>7} {'failed':>6} " \
           f"{'completion':>10} {'reward %':>8}"
    lines = [head, "-" * len(head)]
    for peg, s in by_peg.items():
        lines.append(f"{peg:<11} {s['episodes']:>8} {s['completed']:>9} {s['inserted']:>8} {s['touched']:>7} "
                     f"{s['failed']:>6} {100 * s['completion_rate']:>9.1f}% {s['reward_percent_mean']:>8.1f}")
    return "\n".join(lines)


def as_dicts(results: list[EpisodeResult]) -> list[dict]:
    return [asdict(r) for r in results]


def write_video(path, frames: list, fps: int = 20, min_size: int = 256) -> dict:
    """Write RGB frames ((H, W, 3) uint8) as an .mp4 that browsers play: H.264 (libx264, PyAV's bundled FFmpeg),
    yuv420p, the index at the front (faststart); small frames are enlarged (nearest) to at least `min_size` px.
    ValueError when the file cannot be written."""
    import av
    import cv2

    if not frames:
        raise ValueError("no frames to record")
    h, w = frames[0].shape[:2]
    scale = max(1, -(-min_size // max(h, w)))
    size = (w * scale + (w * scale) % 2, h * scale + (h * scale) % 2)  # yuv420p needs even sides
    if not Path(path).parent.is_dir():
        raise ValueError(f"could not open {path} for writing a video: its folder does not exist")
    try:
        container = av.open(str(path), mode="w", options={"movflags": "+faststart"})
    except (OSError, av.error.FFmpegError) as exc:
        raise ValueError(f"could not open {path} for writing a video: {exc}") from None
    try:
        stream = container.add_stream("libx264", rate=fps, options={"crf": "20", "preset": "veryfast"})
        stream.width, stream.height, stream.pix_fmt = size[0], size[1], "yuv420p"
        for frame in frames:
            image = np.ascontiguousarray(frame)
            if image.shape[:2] != (size[1], size[0]):
                image = cv2.resize(image, size, interpolation=cv2.INTER_NEAREST)
            container.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")))
        container.mux(stream.encode())  # flush the encoder
    finally:
        container.close()
    return {"path": str(path), "frames": len(frames), "width": size[0], "height": size[1], "fps": fps}
