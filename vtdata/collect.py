"""Collection: roll out scripted policies in the cell and write a labelled LeRobot v3.0 dataset.

Design, for speed, determinism and crash safety:
- Episode i is a pure function of (config, i): its peg, policy, box position and
  noise come from the seed and i alone (vtdata.seeding), so the dataset is the
  same whatever the number of workers, machines or restarts.
- Each worker process simulates whole episodes, computes the optical-flow label
  from the simulator's geometry, and writes each episode as its own finalized
  LeRobot dataset (a "shard") into a work folder next to the output, renamed
  into place only when complete. A killed worker loses at most the episode it
  was writing.
- The main process merges the finished shards into the output (vtdata.merge):
  every few seconds while collecting (so an interrupted run leaves a dataset that
  loads, with the episodes finished by then) and once at the end, in episode
  order. The merge computes the labels that need no simulation (F/T contact,
  misaligned partners).
- `resume=True` keeps every finished shard and simulates only the missing
  episodes; the result equals an uninterrupted run of the same config.
- One writer per output: the main process holds a lock in the work folder for
  its lifetime (a second run on the same --out refuses, naming it), its workers
  end with it (kill -9 included) and hold a shared lock that a resume waits on,
  so nothing of a killed run still writes when the next one starts.
- Everything is validated before anything is created; a write that fails (full
  disk, read-only target) fails the run at once, with what was published before
  left loadable.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import multiprocessing
import os
import shutil
import sys
import tempfile
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from vtdata import schema
from vtdata.cell.reward import Outcome
from vtdata.cell.shapes import PEG_SHAPES
from vtdata.files import atomic_write, lock_output, pause_point, remove_tree, wait_until_unlocked, worker_init
from vtdata.labels import AlignmentParams, ContactParams, flow_from_kinematics
from vtdata.merge import DENSE_LABELS_FILE, DatasetError, merge_datasets, read_info
from vtdata.policies import COLLECT_POLICIES, POLICY_NAMES, ExploreConfig, ExplorePolicy, make_policy  # noqa: F401
from vtdata.provenance import code_version
from vtdata.seeding import episode_generator, episode_seeds

SHARD_PREFIX = "ep-"
LOCK_FILE = "lock"  # in the work folder: held by the collecting process for its lifetime
WORKERS_LOCK_FILE = "workers.lock"  # held shared by each worker process for its lifetime
RESUME_HINT = "rerun the collection to complete it (`vt collect ... --resume`; `vt run` resumes its stage itself)"
MAX_WORKER_RESTARTS = 2  # a collection whose worker died starts new workers this many times, then stops
WORKERS_WAIT_S = 30.0  # how long a new run waits for workers of a killed one to be gone (they end within ms)


@dataclass(frozen=True)
class CollectConfig:
    """What a collection makes. Two runs with equal configs make identical datasets."""

    policy: str = "mixed"  # random | heuristic | mixed
    pegs: tuple[str, ...] = ("square",)  # episode i uses pegs[i % len(pegs)]
    episodes: int = 20
    seed: int = 0
    first_episode: int = 0  # episode indices first_episode .. first_episode + episodes - 1 (for shards)
    heuristic_share: float = 0.5  # mixed: probability that an episode is driven by the heuristic
    max_steps: int = 250  # 20 Hz steps per episode at most (12.5 s)
    settle_steps: int = 0  # > 0: a completed episode goes on this many steps (the peg pressed on the floor)
    clearance_mm: float = 2.0
    image_size: int = 128
    tactile: bool = False  # tactile pads at the grasp: observation.tactile (see vtdata.cell.env)
    tactile_size: tuple[int, int] = (16, 16)  # taxels per pad (rows, columns)
    tactile_noise: float = 0.02  # N
    contact: ContactParams = field(default_factory=ContactParams)
    alignment: AlignmentParams = field(default_factory=AlignmentParams)
    # explore: a trained policy (a `vt train-policy --out` folder) drives the first phase instead of random
    # motion, so the data holds the states that policy visits, labelled by the heuristic's insertion after it
    explore_with: str | None = None
    explore_steps: tuple[int, int] = (0, 80)  # explore: steps before the heuristic takes over, drawn per episode

    def __post_init__(self):
        if self.policy not in COLLECT_POLICIES:
            raise ValueError(f"unknown policy {self.policy!r}; choose one of: {', '.join(COLLECT_POLICIES)}")
        pegs = tuple(self.pegs)
        bad = [p for p in pegs if p not in PEG_SHAPES]
        if bad or not pegs:
            raise ValueError(f"unknown peg {', '.join(map(repr, bad)) or '(none)'}; choose from: "
                             f"{', '.join(PEG_SHAPES)}")
        object.__setattr__(self, "pegs", pegs)
        if not (isinstance(self.episodes, int) and self.episodes >= 1):
            raise ValueError(f"episodes must be a whole number >= 1, got {self.episodes!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be a whole number >= 0, got {self.seed!r}")
        if not (isinstance(self.first_episode, int) and self.first_episode >= 0):
            raise ValueError(f"first_episode must be a whole number >= 0, got {self.first_episode!r}")
        if not (0.0 <= self.heuristic_share <= 1.0):
            raise ValueError(f"heuristic_share must be in [0, 1], got {self.heuristic_share!r}")
        if not (isinstance(self.max_steps, int) and 2 <= self.max_steps <= 5000):
            raise ValueError(f"max_steps must be a whole number in [2, 5000], got {self.max_steps!r}")
        if not (isinstance(self.settle_steps, int) and not isinstance(self.settle_steps, bool)
                and 0 <= self.settle_steps <= 100):
            raise ValueError(f"settle_steps must be a whole number in [0, 100], got {self.settle_steps!r}")
        object.__setattr__(self, "tactile_size", tuple(self.tactile_size))
        steps = tuple(self.explore_steps)
        if not (len(steps) == 2 and all(isinstance(n, int) and not isinstance(n, bool) for n in steps)
                and 0 <= steps[0] <= steps[1]):
            raise ValueError(f"explore_steps must be two whole numbers 0 <= LO <= HI (steps before the heuristic "
                             f"takes over), got {self.explore_steps!r}")
        object.__setattr__(self, "explore_steps", steps)
        if self.explore_with is not None:
            if self.policy != "explore":
                raise ValueError(f"explore_with (--explore-with) drives the first phase of the explore policy; the "
                                 f"collection's policy is {self.policy!r}: use --policy explore")
            if not (Path(self.explore_with).expanduser() / "checkpoint.json").is_file():
                raise ValueError(f"explore_with {self.explore_with!r} is not a trained policy (no checkpoint.json): "
                                 f"give a folder from `vt train-policy --out`")
            object.__setattr__(self, "explore_with", str(self.explore_with))
        if not isinstance(self.tactile, bool):
            raise ValueError(f"tactile must be true or false, got {self.tactile!r}")
        from vtdata.cell.env import CellConfig

        CellConfig(**self.cell_options(pegs[0]))  # the cell checks its values (image size, ...) and names the field

    @property
    def tactile_taxels(self) -> tuple[int, int] | None:
        """(rows, columns) of the tactile feature, None without tactile pads."""
        return tuple(int(n) for n in self.tactile_size) if self.tactile else None

    @property
    def indices(self) -> range:
        """The global episode indices this collection simulates."""
        return range(self.first_episode, self.first_episode + self.episodes)

    def episode_plan(self, index: int) -> tuple[str, str]:
        """(peg, policy) of episode `index`."""
        peg = self.pegs[index % len(self.pegs)]
        if self.policy != "mixed":
            return peg, self.policy
        draw = episode_generator(self.seed, index, 2).random()
        return peg, "heuristic" if draw < self.heuristic_share else "random"

    def cell_options(self, peg: str) -> dict:
        options = {"peg": peg, "clearance_mm": self.clearance_mm, "image_size": self.image_size,
                   "max_steps": self.max_steps}
        if self.settle_steps:  # the collection, not the cell, ends a completed episode
            options["terminate_on_completion"] = False
        if self.tactile:
            options.update(tactile=True, tactile_size=tuple(self.tactile_size), tactile_noise=self.tactile_noise)
        return options

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["pegs"] = list(self.pegs)
        if self.tactile:
            d["tactile_size"] = list(self.tactile_size)
        else:  # collections without pads keep the dict (and so the pipeline fingerprint) they always had
            for key in ("tactile", "tactile_size", "tactile_noise"):
                d.pop(key)
        if not self.settle_steps:  # the same for collections that stop at completion
            d.pop("settle_steps")
        if self.explore_with is None:  # and for those without a trained explorer
            d.pop("explore_with")
        else:  # where it came from: the weights, not only the path
            meta = json.loads((Path(self.explore_with).expanduser() / "checkpoint.json").read_text(encoding="utf-8"))
            d["explore_with_weights"] = (meta.get("files") or {}).get("model.safetensors")
        if self.explore_steps == (0, 80):
            d.pop("explore_steps")
        else:
            d["explore_steps"] = list(self.explore_steps)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "CollectConfig":
        d = dict(d)
        d["pegs"] = tuple(d["pegs"])
        if "tactile_size" in d:
            d["tactile_size"] = tuple(d["tactile_size"])
        d.pop("explore_with_weights", None)
        if "explore_steps" in d:
            d["explore_steps"] = tuple(d["explore_steps"])
        d["contact"] = ContactParams(**d["contact"])
        d["alignment"] = AlignmentParams(**d["alignment"])
        return cls(**d)


# --- one episode, in a worker -------------------------------------------------------
_envs: dict = {}


def _env_for(config: CollectConfig, peg: str):
    from vtdata.cell.env import PegInsertionEnv

    key = (peg, config.clearance_mm, config.image_size, config.max_steps, config.tactile_taxels,
           config.tactile_noise, config.settle_steps > 0)
    if key not in _envs:
        _envs[key] = PegInsertionEnv(**config.cell_options(peg))
    return _envs[key]


def simulate_episode(config: CollectConfig, index: int) -> tuple[dict[str, np.ndarray], dict]:
    """Roll out episode `index`; returns its frames (feature -> (T, ...) array) and a summary."""
    peg, policy_name = config.episode_plan(index)
    env = _env_for(config, peg)
    if policy_name == "explore" and (config.explore_with is not None or config.explore_steps != (0, 80)):
        first = None
        if config.explore_with is not None:
            from vtrl.policy import make_policy_runner  # the trained explorer (loaded once per worker)

            first = make_policy_runner(str(Path(config.explore_with).expanduser()), env)
        policy = ExplorePolicy(env.config.max_displacement, ExploreConfig(random_steps=config.explore_steps), first)
    else:
        policy = make_policy(policy_name, env.config.max_displacement)
    env_seed, rng = episode_seeds(config.seed, index)
    obs, info = env.reset(seed=env_seed)
    policy.reset(rng, info)
    renderer = env.renderer
    intrinsics = renderer.intrinsics()
    cam_to_world = renderer.camera_to_world(env.data)
    bodies, poses = renderer.render_segmentation(env.data), env.body_poses()
    columns: dict[str, list] = {key: [] for key in schema.features(config.image_size, config.tactile_taxels)}
    bound = env.config.max_displacement
    completed_at = None
    while True:
        action = np.clip(np.asarray(policy.act(obs, info), dtype=np.float64), -bound, bound)
        next_obs, reward, terminated, truncated, next_info = env.step(action)
        if config.settle_steps:  # the cell goes on after completion; the episode ends settle_steps later
            if completed_at is None and next_info["completed"]:
                completed_at = next_info["step"]
            if completed_at is not None and next_info["step"] >= completed_at + config.settle_steps:
                terminated = True
        next_bodies, next_poses = renderer.render_segmentation(env.data), env.body_poses()
        flow, valid = flow_from_kinematics(obs["depth"][..., 0], bodies, poses, next_poses, intrinsics,
                                           cam_to_world, depth1=next_obs["depth"][..., 0])
        done = terminated or truncated
        frame = {
            schema.RGB: obs["rgb"],
            schema.DEPTH: obs["depth"],
            schema.STATE: obs["proprio"],
            schema.FORCE_TORQUE: obs["ft"],
            schema.ACTION: action.astype(np.float32),
            schema.REWARD: np.array([reward], np.float32),
            schema.DONE: np.array([done]),
            schema.SUCCESS: np.array([next_info["completed"]]),
            schema.FLOW: flow.astype(np.float32),
            schema.FLOW_MASK: valid[..., None].astype(bool),
            schema.CONTACT_NEXT: np.array([False]),  # computed from the F/T stream at merge time
            schema.PARTNER: np.array([-1], np.int64),  # ditto
            schema.PARTNER_SHIFT: np.array([0], np.int64),
            schema.TRUTH_CONTACT_NEXT: np.array([next_info["contact"]]),
            schema.TRUTH_PEG_POS: info["peg_pos_in_hole"].astype(np.float32),
            schema.TRUTH_PEG_QUAT: info["peg_quat_in_hole"].astype(np.float32),
            # After the transition, as the other truth.* labels: an episode that completes ends on that step,
            # so the outcome before it would never read "completed".
            schema.TRUTH_OUTCOME: np.array([Outcome[next_info["outcome"].upper()].value], np.int64),
            schema.POLICY: np.array([schema.POLICY_IDS[policy_name]], np.int64),
        }
        if config.tactile:
            frame[schema.TACTILE] = obs["tactile"]
        for key, value in frame.items():
            columns[key].append(value)
        obs, info, bodies, poses = next_obs, next_info, next_bodies, next_poses
        if done:
            break
    frames = {key: np.stack(values) for key, values in columns.items()}
    summary = {"index": index, "peg": peg, "policy": policy_name, "frames": len(frames[schema.ACTION]),
               "outcome": info["outcome"], "sim_fault": info["sim_fault"], "env_seed": env_seed}
    return frames, summary


RGB_ENCODER = dict(vcodec="h264", pix_fmt="yuv420p", g=2, crf=18, preset="veryfast")


def _create_shard(root: Path, features: dict, image_writer_threads: int):
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset.create(
        repo_id="vt/shard", fps=schema.FPS, features=features, root=root,
        robot_type="kuka_iiwa7", use_videos=True,
        # Per-episode encoding (not streaming): lerobot's streaming encoder updates quantile
        # histograms on every frame, where the per-episode path samples frames for stats; it
        # costs 4.4 instead of 6.2 ms of CPU a frame. The one video is RGB (depth is an array).
        rgb_encoder=RGBEncoderConfig(**RGB_ENCODER), streaming_encoding=False,
        image_writer_threads=image_writer_threads,
    )


def write_shard(frames: dict[str, np.ndarray], summary: dict, config: CollectConfig, root: Path) -> None:
    """Write one episode as a finalized LeRobot dataset at `root` (which must not exist).

    The episode is in memory already, so it goes to lerobot's episode writer whole rather than frame by frame:
    lerobot's recording API (write_shard_lerobot) writes every camera frame as a PNG, reads them all back to
    encode the video and a hundred of them again for the statistics, and checks each frame's every feature,
    which cost as much as the physics (7.6 ms a frame against 8.1). Here the video is encoded from the frames
    themselves with lerobot's encoder settings, the statistics are lerobot's own functions on the same sampled
    frames, and lerobot's writer stores the parquet, the video and the metadata: the same shard (test_collect
    compares the two) for about half the time. Uses lerobot 0.6.1's DatasetWriter internals (lerobot is pinned).
    """
    pause_point("collect.writing-shard")
    from lerobot.datasets import dataset_writer
    from lerobot.datasets.compute_stats import auto_downsample_height_width, compute_episode_stats, sample_indices

    features = schema.shard_features(config.image_size, config.tactile_taxels)
    if not any(f["dtype"] == "image" for f in features.values()):
        dataset_writer.embed_images = _no_images_to_embed
    n = int(summary["frames"])
    for key, ft in features.items():
        if key not in frames:
            continue
        if frames[key].shape[0] != n or tuple(frames[key].shape[1:]) != tuple(ft["shape"]):
            raise ValueError(f"episode {summary['index']}: {key} has shape {frames[key].shape}, the schema says "
                             f"({n}, {', '.join(map(str, ft['shape']))})")
        want = np.dtype("uint8" if ft["dtype"] in ("video", "image") else ft["dtype"])
        if frames[key].dtype != want:  # lerobot's add_frame refuses these; its statistics would see the wrong type
            raise ValueError(f"episode {summary['index']}: {key} is {frames[key].dtype}, the schema says {want}")
    dataset = _create_shard(root, features, image_writer_threads=0)
    writer, meta = dataset.writer, dataset.meta
    if meta.depth_keys:  # encode_video and the /255 of the statistics are for RGB videos
        raise ValueError(f"write_shard writes RGB videos only; the schema has depth videos {meta.depth_keys}")
    task = schema.task_sentence(summary["peg"])
    episode = 0
    meta.save_episode_tasks([task])
    buffer: dict[str, np.ndarray] = {}
    stats: dict[str, dict] = {}
    videos = [k for k, ft in meta.features.items() if ft["dtype"] == "video"]
    for key, ft in meta.features.items():  # lerobot's order, so the episode's stats columns come out the same
        if key == "frame_index":
            buffer[key] = np.arange(n)
        elif key == "timestamp":
            buffer[key] = np.arange(n) / meta.fps
        elif key == "index":
            buffer[key] = np.arange(n)
        elif key == "episode_index":
            buffer[key] = np.full(n, episode)
        elif key == "task_index":
            buffer[key] = np.full(n, meta.get_task_index(task))
        elif key in videos:
            images = frames[key][sample_indices(n)].transpose(0, 3, 1, 2)  # what sample_images reads back
            images = np.stack([auto_downsample_height_width(im) for im in images])
            video = uint8_image_stats(images)
            stats[key] = {k: v if k == "count" else np.squeeze(v / 255.0, axis=0) for k, v in video.items()}
            continue
        else:
            values = frames[key]
            buffer[key] = values.reshape(n) if tuple(ft["shape"]) == (1,) else values
        stats.update(compute_episode_stats({key: buffer[key]}, {key: ft}))
    try:
        metadata = writer._save_episode_data(buffer)
        for key in videos:
            path = Path(tempfile.mkdtemp(dir=root)) / f"{key}_{episode:03d}.mp4"
            encode_video(frames[key], path, meta.fps, threads=writer._encoder_threads)
            metadata.update(writer._save_episode_video(key, episode, temp_path=path))
        meta.save_episode(episode, n, [task], stats, metadata)
        dataset.finalize()
    except BaseException:
        with contextlib.suppress(Exception):
            writer.close_writer()
        raise
    # The dense labels go beside the shard; the merge adds them as columns.
    np.savez(root / DENSE_LABELS_FILE, **{key: frames[key] for key in schema.DENSE_COLUMNS})
    (root / "meta" / "vt_episode.json").write_text(json.dumps(summary))


def uint8_image_stats(images: np.ndarray) -> dict[str, np.ndarray]:
    """lerobot's get_feature_stats(images, axis=(0, 2, 3), keepdims=True) for (N, C, H, W) uint8 images, from
    each channel's 256 value counts: min, max, the 5000-bin histograms and so the quantiles and count are
    lerobot's exactly; mean and std come from float64 sums rounded to float32 once, where lerobot accumulates
    N*H*W values in float32 (its std is off by up to 0.5 % on 128 px frames). lerobot reduces a (N*H*W, C) float32 copy along its long
    axis, 0.3 s for a hundred 128 px frames; this takes a few ms."""
    from lerobot.datasets.compute_stats import RunningQuantileStats, _reshape_stats_by_axis

    n, c = images.shape[:2]
    counts = np.stack([np.bincount(images[:, i].ravel(), minlength=256) for i in range(c)]).astype(np.float64)
    values = np.arange(256, dtype=np.float64)
    total = float(counts[0].sum())
    running = RunningQuantileStats()
    running._count = int(total)
    running._mean = ((counts @ values) / total).astype(np.float32)
    running._mean_of_squares = ((counts @ values ** 2) / total).astype(np.float32)
    running._min = np.array([values[row > 0].min() for row in counts], np.float32)
    running._max = np.array([values[row > 0].max() for row in counts], np.float32)
    bins = running._num_quantile_bins
    # the edges exactly as RunningQuantileStats.update draws them from the first batch's float32 min and max
    running._bin_edges = [np.linspace(running._min[i] - 1e-10, running._max[i] + 1e-10, bins + 1) for i in range(c)]
    running._histograms = [np.histogram(values.astype(np.float32), bins=running._bin_edges[i], weights=counts[i])[0]
                           for i in range(c)]
    stats = running.get_statistics()
    mean = (counts @ values) / total  # the spread from float64 sums (get_statistics subtracts float32 ones)
    stats["std"] = np.sqrt(np.maximum(0.0, (counts @ values ** 2) / total - mean ** 2)).astype(np.float32)
    stats["count"] = np.array([n])
    return _reshape_stats_by_axis(stats, (0, 2, 3), True, images.shape)


def encode_video(frames: np.ndarray, path: Path, fps: int, threads: int | None = None) -> None:
    """(T, H, W, 3) uint8 frames to an mp4 with RGB_ENCODER's settings: lerobot's encode_video_frames loop, fed
    the arrays instead of PNG files read back from disk."""
    import av
    from lerobot.configs.video import RGBEncoderConfig

    encoder = RGBEncoderConfig(**RGB_ENCODER)
    with av.open(str(path), "w") as output:
        stream = output.add_stream(encoder.vcodec, fps, options=encoder.get_codec_options(threads, as_strings=True))
        stream.pix_fmt = encoder.pix_fmt
        stream.height, stream.width = frames.shape[1:3]
        for frame in frames:
            packet = stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24"))
            if packet:
                output.mux(packet)
        packet = stream.encode()
        if packet:
            output.mux(packet)


def write_shard_lerobot(frames: dict[str, np.ndarray], summary: dict, config: CollectConfig, root: Path) -> None:
    """The shard written frame by frame through lerobot's public recording API (add_frame, save_episode): what
    collection did before write_shard; kept as the reference that `vt bench collect` times write_shard against
    and the tests compare its shards with."""
    from lerobot.datasets import dataset_writer

    # lerobot 0.6.1 runs an HF datasets map over every row to embed image bytes even
    # when a dataset has no image features (ours has videos only): about 7 ms a frame
    # of pure overhead. Skip it exactly when there is nothing to embed.
    features = schema.shard_features(config.image_size, config.tactile_taxels)
    if not any(f["dtype"] == "image" for f in features.values()):
        dataset_writer.embed_images = _no_images_to_embed
    dataset = _create_shard(root, features, image_writer_threads=2)
    task = schema.task_sentence(summary["peg"])
    n = summary["frames"]
    written = [k for k in frames if k not in schema.DENSE_COLUMNS]
    failed = _ImageWriteErrors()
    image_log = logging.getLogger("lerobot.datasets.image_writer")
    image_log.addFilter(failed)
    try:
        for t in range(n):
            frame = {key: frames[key][t] for key in written}
            frame["task"] = task
            dataset.add_frame(frame)
            failed.check()
        # Our workers are the parallelism: lerobot's parallel encoding would fork two more
        # processes per episode.
        dataset.save_episode(parallel_encoding=False)
        failed.check()
        dataset.finalize()
    except BaseException:
        writer = getattr(getattr(dataset, "writer", None), "image_writer", None)
        if writer is not None:  # let its queue run out while its errors are still caught here
            with contextlib.suppress(Exception):
                writer.wait_until_done()
        raise
    finally:
        image_log.removeFilter(failed)
    # The dense labels go beside the shard; the merge adds them as columns.
    np.savez(root / DENSE_LABELS_FILE, **{key: frames[key] for key in schema.DENSE_COLUMNS})
    (root / "meta" / "vt_episode.json").write_text(json.dumps(summary))


def _no_images_to_embed(dataset):
    return dataset


class _ImageWriteErrors(logging.Filter):
    """lerobot's image writer logs a frame it failed to write and goes on, so a full disk printed a line a
    frame and an episode could lose frames silently: keep the first such error (instead of the line) and
    raise it."""

    def __init__(self):
        super().__init__()
        self.error: BaseException | None = None

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args if isinstance(record.args, tuple) else ()
        if len(args) == 2 and isinstance(args[1], BaseException):
            if self.error is None:
                exc = args[1]
                self.error = OSError(exc.errno, exc.strerror or str(exc), str(args[0])) \
                    if isinstance(exc, OSError) and exc.errno else exc
            return False
        return True

    def check(self) -> None:
        if self.error is not None:
            raise self.error


def _shard_dir(work: Path, index: int) -> Path:
    return work / "episodes" / f"{SHARD_PREFIX}{index:06d}"


def collect_episode(config: CollectConfig, work: str, index: int, writer: str = "direct") -> dict:
    """Worker task: simulate episode `index` and publish its shard atomically. Returns its summary."""
    _quiet_encoders()
    if os.environ.get("OMP_NUM_THREADS") == "1":
        import torch

        torch.set_num_threads(1)
    final = _shard_dir(Path(work), index)
    tmp = final.parent / f".{final.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:6]}"
    started = time.perf_counter()
    frames, summary = simulate_episode(config, index)
    simulated = time.perf_counter()
    try:
        (write_shard if writer == "direct" else write_shard_lerobot)(frames, summary, config, tmp)
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    pause_point("collect.shard-written")
    done = time.perf_counter()
    summary.update(seconds=done - started, simulate_seconds=simulated - started, write_seconds=done - simulated)
    return summary


def _quiet_encoders() -> None:
    """x265 and libx264 print a screenful per episode; keep the progress bar readable."""
    try:
        import av

        av.logging.set_level(av.logging.ERROR)
        # lerobot's encoder restores libav's native logger (level INFO) after every video, which then
        # prints libx264's statistics: keep ours.
        av.logging.restore_default_callback = lambda: None
    except Exception:  # logging is cosmetic
        pass


# --- the whole collection ---------------------------------------------------------
def _one_thread_per_worker() -> dict[str, str]:
    """Workers are the parallelism: keep the rasterizer, BLAS, torch and x265 from each
    starting a thread per core (K workers x 2 cores of threads thrash a 2-core machine).
    The environment of each worker (set by its initializer: the pool starts workers
    lazily, at submit time)."""
    names = ("LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    return {n: os.environ.get(n, "1") for n in names}


def work_dir(out: Path) -> Path:
    return out.parent / f".{out.name}.vt-work"


def check_out(out: Path) -> None:
    """ValueError when `out` cannot become a dataset folder: it is a file, or its parent is."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a dataset folder; choose a folder that does not exist yet")
    parent = out.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"--out {out}: {parent} is a file, not a folder; choose another --out")


def _finished_dataset_error(out: Path) -> ValueError:
    if (out / "meta" / "info.json").is_file():
        return ValueError(f"{out} exists and holds a finished dataset; choose another --out (nothing was "
                          f"overwritten)")
    return ValueError(f"{out} exists and is not a dataset that vt collect is writing; choose a folder that does "
                      f"not exist yet (nothing was overwritten)")


def finished_shards(work: Path) -> dict[int, Path]:
    episodes = work / "episodes"
    found = {}
    if episodes.is_dir():
        for p in episodes.iterdir():
            if p.name.startswith(SHARD_PREFIX) and (p / "meta" / "vt_episode.json").is_file():
                found[int(p.name[len(SHARD_PREFIX):])] = p
    return found


def _vt_meta(config: CollectConfig, intrinsics_and_extrinsics: dict) -> dict:
    return {
        "generator": "vt collect",
        "config": config.to_dict(),
        "code_version": code_version(),
        "seed": config.seed,
        "episode_seeds": "episode i: env reset seed and policy generator from numpy SeedSequence([seed, i, 0|1])",
        "camera": intrinsics_and_extrinsics,
        "label_definitions": {
            schema.FLOW: "per-pixel image motion from frame t to t+1 of the surface point seen at t, from depth, "
                         "per-pixel body identity and body poses (pixels; x = columns right, y = rows down)",
            schema.FLOW_MASK: "1 where the moved point stays in the image, in front of the camera, and is not "
                              "occluded at t+1 (depth test)",
            schema.CONTACT_NEXT: "F/T heuristic: hysteresis on the smoothed force magnitude of the window "
                                 "observed at t+1 (the last frame uses its own window)",
            schema.PARTNER: "frame whose F/T and proprioception form a time-misaligned pair with this frame's "
                            "images; shifts in [min_shift, max_shift] steps, sign drawn per frame",
            schema.TRUTH_CONTACT_NEXT: "simulator: the tool touched the box during the transition t -> t+1",
        },
    }


def _check_resume(config: CollectConfig, saved: dict, resume: bool, out: Path, work: Path) -> None:
    if not resume:
        raise ValueError(f"{out} has an unfinished collection ({work}); pass --resume to continue it, or "
                         f"delete {work} to start over")
    if saved != config.to_dict():
        diff = sorted(k for k in config.to_dict() if saved.get(k) != config.to_dict()[k])
        raise ValueError(f"--resume needs the same configuration as the interrupted run; these differ: "
                         f"{', '.join(diff)}")


def _camera_meta(config: CollectConfig) -> dict:
    env = _env_for(config, config.pegs[0])
    env.reset(seed=0)
    r = env.renderer
    return {"name": schema.CAMERA, "width": config.image_size, "height": config.image_size,
            "intrinsics": r.intrinsics().tolist(), "camera_to_world": r.camera_to_world(env.data).tolist(),
            "convention": "camera looks along its -z, x right, y up; pixel (row r, col c) centre at "
                          "(c + 0.5, r + 0.5); depth along the optical axis (m), at most 3 m"}


SHARD_WRITERS = ("direct", "lerobot")  # write_shard, write_shard_lerobot (the reference `vt bench collect` times)


def _run_pool(config: CollectConfig, work: Path, todo: list[int], workers: int, writer: str,
              finished: Callable[[dict], None]) -> None:
    """Collect the episodes `todo` on a pool of `workers` processes, calling `finished` with each summary.
    Raises BrokenProcessPool when a worker dies."""
    ctx = multiprocessing.get_context("spawn")
    # Workers end with this process (kill -9 included) and hold the workers' lock while they live.
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=worker_init,
                               initargs=(os.getpid(), str(work / WORKERS_LOCK_FILE), _one_thread_per_worker()))
    try:
        pending = {pool.submit(collect_episode, config, str(work), i, writer) for i in todo}
        while pending:
            complete, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in complete:
                finished(fut.result())
    finally:
        # On Ctrl-C or an error: drop the episodes not started; the running ones finish
        # their shard (or leave a temporary folder that --resume clears).
        pool.shutdown(wait=True, cancel_futures=True)


def collect(config: CollectConfig, out: Path, *, workers: int = 1, resume: bool = False,
            publish_every: float = 10.0, progress: Callable[[dict], None] | None = None,
            writer: str = "direct") -> dict:
    """Collect `config.episodes` episodes into the dataset `out`; returns a summary.

    `writer`: how a worker writes its episode's shard (SHARD_WRITERS; "lerobot" only for the benchmark).

    Raises ValueError for a bad request (an existing output without resume, a
    resume with another config). A worker crash or Ctrl-C publishes what finished
    and re-raises; `resume=True` continues.
    """
    if writer not in SHARD_WRITERS:
        raise ValueError(f"unknown shard writer {writer!r}; choose one of: {', '.join(SHARD_WRITERS)}")
    out = Path(out)
    work = work_dir(out)
    config_file = work / "config.json"
    check_out(out)
    if out.exists() and not work.exists():
        if resume and (out / "meta" / "info.json").is_file():
            info = read_info(out)
            if (info.get("vt") or {}).get("config") == config.to_dict():
                return {"episodes": info["total_episodes"], "frames": info["total_frames"], "simulated": 0,
                        "note": "already complete"}
        raise _finished_dataset_error(out)
    lock = lock_output(work / LOCK_FILE, f"{out}") if work.is_dir() else None  # first: is another run on it?
    saved = json.loads(config_file.read_text()) if config_file.exists() else None
    if saved is not None:
        _check_resume(config, saved, resume, out, work)

    _quiet_encoders()
    # Import what the merge needs now: a Ctrl-C that lands inside a first import would leave
    # half-initialized modules, and the publish that follows it could not run.
    import lerobot.datasets.compute_stats  # noqa: F401
    import lerobot.datasets.feature_utils  # noqa: F401
    import lerobot.datasets.io_utils  # noqa: F401

    meta = _vt_meta(config, _camera_meta(config))  # everything is checked: now the first write
    created = not work.exists()
    (work / "episodes").mkdir(parents=True, exist_ok=True)
    lock = lock or lock_output(work / LOCK_FILE, f"{out}")  # noqa: F841  (one writer, until collect returns)
    saved = json.loads(config_file.read_text()) if config_file.exists() else None  # again, under the lock
    if saved is not None:
        _check_resume(config, saved, resume, out, work)
    elif out.exists():  # a run that finished meanwhile, or a folder of someone else's
        if created:
            remove_tree(work)
        raise _finished_dataset_error(out)

    def clear_stale() -> None:
        # Nothing of an earlier, killed run (or a dead pool) still writes: its workers hold the workers' lock
        # until they are gone. Then its half-written shards go (a killed publish: see merge_datasets).
        wait_until_unlocked(work / WORKERS_LOCK_FILE, WORKERS_WAIT_S, str(out))
        for stale in (work / "episodes").glob(f".{SHARD_PREFIX}*"):
            remove_tree(stale)

    clear_stale()
    if saved is None:
        atomic_write(config_file, json.dumps(config.to_dict(), indent=2).encode("utf-8"))
    tasks = [schema.task_sentence(p) for p in dict.fromkeys(config.pegs)]
    done = finished_shards(work)
    todo = [i for i in config.indices if i not in done]
    started = time.perf_counter()
    summaries: list[dict] = []
    last_publish = time.monotonic()
    published = len(done)

    def publish_after_error() -> None:
        """Publish what finished, best effort: an error here (the disk is still full) must not hide the first."""
        try:
            publish()
        except Exception:  # noqa: BLE001
            pass

    def publish() -> None:
        nonlocal last_publish, published
        shards = finished_shards(work)
        if shards and (len(shards) != published or not out.exists()):
            merge_datasets([shards[i] for i in sorted(shards)], out, contact=config.contact,
                           alignment=config.alignment, vt_meta=meta, replace=True, tasks=tasks,
                           episode_cache=work / "merged")
            published = len(shards)
        last_publish = time.monotonic()

    def finished(summary: dict) -> None:
        summaries.append(summary)
        if progress:
            progress(summary)
        if time.monotonic() - last_publish >= publish_every:
            publish()

    try:
        if workers <= 1:
            for i in todo:
                finished(collect_episode(config, str(work), i, writer))
        else:
            restarts = 0
            while todo:
                try:
                    _run_pool(config, work, todo, workers, writer, finished)
                    break
                except BrokenProcessPool as exc:
                    # A worker died (a native crash: a signal, glibc's heap check). The episodes are
                    # deterministic per index, so the ones it was writing are redone by new workers.
                    if restarts >= MAX_WORKER_RESTARTS:
                        raise
                    restarts += 1
                    clear_stale()
                    done = finished_shards(work)
                    todo = [i for i in config.indices if i not in done]
                    print(f"vt collect: a collection worker died ({exc}); starting new workers (restart {restarts} of "
                          f"{MAX_WORKER_RESTARTS}); {len(done)} finished episodes are kept, {len(todo)} "
                          f"to go", file=sys.stderr, flush=True)
    except BrokenProcessPool as exc:
        publish_after_error()
        raise RuntimeError(f"a collection worker died ({exc}) {MAX_WORKER_RESTARTS + 1} times; "
                           f"{len(finished_shards(work))} finished episodes are kept in {out}; the workers' "
                           f"error output above says where it died; {RESUME_HINT}") from None
    except BaseException:
        publish_after_error()
        raise
    shards = finished_shards(work)
    missing = [i for i in config.indices if i not in shards]
    if missing:
        raise RuntimeError(f"episodes {missing[:10]} did not finish; {RESUME_HINT}")
    ordered = [shards[i] for i in config.indices]
    episodes = [json.loads((p / "meta" / "vt_episode.json").read_text()) for p in ordered]
    result = merge_datasets(ordered, out, contact=config.contact, alignment=config.alignment, vt_meta=meta,
                            replace=True, tasks=tasks, episode_cache=work / "merged")
    pause_point("collect.published")
    shutil.rmtree(work)
    elapsed = time.perf_counter() - started
    frames_new = sum(s["frames"] for s in summaries)
    outcomes = {label: sum(e["outcome"] == label for e in episodes) for label in ("completed", "inserted",
                                                                                   "touched", "failed")}
    result.update(
        outcomes=outcomes,
        policies={p: sum(e["policy"] == p for e in episodes) for p in POLICY_NAMES},
        sim_faults=sum(bool(e["sim_fault"]) for e in episodes),
        simulated=len(summaries),
        seconds=round(elapsed, 2),
        frames_per_s=round(frames_new / elapsed, 1) if elapsed > 0 else math.nan,
    )
    return result


__all__ = ["CollectConfig", "collect", "simulate_episode", "DatasetError"]
