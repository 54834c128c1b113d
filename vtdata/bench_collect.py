"""`vt bench collect`: labelled frames/s end to end into a finalized dataset, by number of workers.

End to end means from the call to a finalized, merged dataset on disk: worker
start-up, simulation, rendering, flow labels, video encoding, shard writing and
the merge all count. The same collection runs once per worker count, side by
side, so the scaling with cores is measured on one machine in one run.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from vtdata.collect import CollectConfig, collect
from vtdata.labels import AlignmentParams


def bench_collect(episodes: int = 20, max_steps: int = 250, image_size: int = 128,
                  workers: tuple[int, ...] = (1, 2), policy: str = "random", seed: int = 0) -> dict:
    """Collect the same dataset with each worker count; frames/s for each and the speed-up.

    The random policy is the default because its episodes run to max_steps, so
    every run has the same number of frames.
    """
    config = CollectConfig(policy=policy, pegs=("square", "round", "triangle", "semicircle", "hexagon"),
                           episodes=episodes, seed=seed, max_steps=max_steps, image_size=image_size,
                           alignment=AlignmentParams(seed=seed))
    runs = {}
    with tempfile.TemporaryDirectory(prefix="vt-bench-collect-") as tmp:
        for k in workers:
            out = Path(tmp) / f"workers{k}"
            episodes_done: list[dict] = []
            started = time.perf_counter()
            result = collect(config, out, workers=k, publish_every=10.0, progress=episodes_done.append)
            elapsed = time.perf_counter() - started
            frames = result["frames"]
            runs[k] = {"workers": k, "frames": frames, "seconds": round(elapsed, 2),
                       "frames_per_s": round(frames / elapsed, 1),
                       # where a worker's time goes, per frame (ms): simulation with labels, shard writing
                       "simulate_ms_per_frame": round(1000 * sum(e["simulate_seconds"] for e in episodes_done)
                                                      / frames, 2),
                       "write_ms_per_frame": round(1000 * sum(e["write_seconds"] for e in episodes_done)
                                                   / frames, 2)}
            shutil.rmtree(out)
    base = runs[min(runs)]["frames_per_s"]
    return {
        "episodes": episodes, "max_steps": max_steps, "image_size": image_size, "policy": policy,
        "runs": list(runs.values()),
        "speedup": {str(k): round(r["frames_per_s"] / base, 2) for k, r in runs.items()},
    }
