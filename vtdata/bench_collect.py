"""`vt bench collect`: labelled frames/s end to end into a finalized dataset, by shard writer and worker count.

End to end means from the call to a finalized, merged dataset on disk: worker
start-up, simulation, rendering, flow labels, video encoding, shard writing and
the merge all count. The same collection runs with lerobot's frame-by-frame
recording API as the shard writer (what collection used before: the reference)
and with vt's episode writer (vtdata.collect.write_shard), side by side in one
run, and with vt's writer on one worker for the scaling with cores.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from vtdata.collect import CollectConfig, collect
from vtdata.labels import AlignmentParams

TARGET_FRAMES_PER_S = 150.0  # with 2 workers on the 2-core machine (issue: speed, measured side by side)


def bench_collect(episodes: int = 20, max_steps: int = 250, image_size: int = 128, workers: int = 2,
                  policy: str = "random", seed: int = 0, runs: tuple[tuple[str, int], ...] | None = None) -> dict:
    """Collect the same dataset with each (writer, workers) of `runs` (default: lerobot's writer and vt's with
    `workers`, then vt's with 1); frames/s for each, vt's over lerobot's and the speed-up over 1 worker.

    The random policy is the default because its episodes run to max_steps, so
    every run has the same number of frames.
    """
    config = CollectConfig(policy=policy, pegs=("square", "round", "triangle", "semicircle", "hexagon"),
                           episodes=episodes, seed=seed, max_steps=max_steps, image_size=image_size,
                           alignment=AlignmentParams(seed=seed))
    runs = runs or (("lerobot", workers), ("direct", workers), ("direct", 1))
    results = []
    with tempfile.TemporaryDirectory(prefix="vt-bench-collect-") as tmp:
        for writer, k in runs:
            out = Path(tmp) / f"{writer}-workers{k}"
            episodes_done: list[dict] = []
            started = time.perf_counter()
            result = collect(config, out, workers=k, publish_every=10.0, progress=episodes_done.append,
                             writer=writer)
            elapsed = time.perf_counter() - started
            frames = result["frames"]
            results.append({"writer": writer, "workers": k, "frames": frames, "seconds": round(elapsed, 2),
                            "frames_per_s": round(frames / elapsed, 1),
                            # where a worker's time goes, per frame (ms): simulation with labels, shard writing
                            "simulate_ms_per_frame": round(1000 * sum(e["simulate_seconds"] for e in episodes_done)
                                                           / frames, 2),
                            "write_ms_per_frame": round(1000 * sum(e["write_seconds"] for e in episodes_done)
                                                        / frames, 2)})
            shutil.rmtree(out)
    by = {(r["writer"], r["workers"]): r["frames_per_s"] for r in results}
    summary = {"episodes": episodes, "max_steps": max_steps, "image_size": image_size, "policy": policy,
               "runs": results, "target_frames_per_s": TARGET_FRAMES_PER_S, "target_workers": workers}
    if ("direct", workers) in by and ("lerobot", workers) in by:
        summary["direct_over_lerobot"] = round(by[("direct", workers)] / by[("lerobot", workers)], 2)
    if ("direct", workers) in by and ("direct", 1) in by:
        summary["speedup"] = round(by[("direct", workers)] / by[("direct", 1)], 2)
    if ("direct", workers) in by:
        summary["target_met"] = by[("direct", workers)] >= TARGET_FRAMES_PER_S
    return summary
