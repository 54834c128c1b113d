"""Training samples for the vision-and-touch representation, read straight from a vt LeRobot v3.0 dataset.

`LeRobotDataset.__getitem__` converts Arrow rows to Python lists for every
array feature (40-65 ms a frame for a 128 x 128 x 2 flow field) and seeks and
decodes the video for every frame. `TrainingSamples` instead works an episode
at a time: the first sample of an episode reads the episode's parquet columns
once into numpy (`vtdata.merge.column_to_numpy`) and decodes its RGB video file
sequentially once, then every frame of that episode is an in-memory slice. Each
process (main or DataLoader worker) keeps its own LRU of decoded episodes,
bounded in bytes (`cache_mb`); nothing is decoded before the first sample, so a
`TrainingSamples` is cheap to pickle into spawn workers.

Decoding matches lerobot's reader: RGB frames are picked by the same
nearest-timestamp rule (`from_timestamp + timestamp`, tolerance 1e-4 s) and
scaled as `uint8 -> float32 / 255`; depth (metres) is the observation.depth
array column, read like the flow. The RGB decoder is torchcodec when it is
usable (faster than PyAV here, the same pixels), else PyAV. (Datasets of the
older layout, with a depth video, are rewritten by `vt label`, which decodes
that video with `_decode_depth`: PyAV and lerobot's own dequantization.)

Access patterns: sequential order and any order that stays within a few
episodes at a time are cheap (each episode is decoded once per pass). A fully
random order over more episodes than the cache holds decodes an episode for
almost every sample. Shuffle with `EpisodeBlockSampler` (num_workers=0: random
episode order, then random frame order within blocks of `block_episodes`
episodes) or, with DataLoader workers, with `EpisodeBatchSampler`: a DataLoader
hands batch i to worker i % K, so a plain sampler makes every worker decode
every episode; EpisodeBatchSampler deals the episodes into K streams, one per
worker, so each episode is decoded once per epoch. Each process's cache should
hold `block_episodes` episodes. Use `multiprocessing_context="spawn"` (as
lerobot-train does): forking a process that has already decoded video can hang.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from vtdata import schema
from vtdata.merge import DatasetError, column_to_numpy, read_episodes, read_info, read_parquet

TOLERANCE_S = 1e-4  # lerobot's default tolerance between a query timestamp and a decoded frame
DEFAULT_CACHE_MB = 512.0  # per process; a 128 px, 250-frame episode takes about 66 MB decoded
VIDEO_BACKENDS = ("auto", "torchcodec", "pyav")

# The parquet columns an episode load reads (the truth.* and info.* columns are not needed): the small ones
# first (their timestamps say which video frames to decode), then the dense labels while the videos decode.
_SMALL_COLUMNS = ("timestamp", schema.STATE, schema.FORCE_TORQUE, schema.ACTION, schema.CONTACT_NEXT, schema.PARTNER)
_DENSE_COLUMNS = (schema.DEPTH, schema.FLOW, schema.FLOW_MASK)
SAMPLE_KEYS = ("rgb", "depth", "ft", "proprio", "action", "flow", "flow_mask", "contact_next", "ee_next",
               "touch_offset", "has_touch", "hole_offset", "has_hole", "ft_partner", "proprio_partner", "has_partner", "episode_index", "index")


def touch_targets(ee: np.ndarray, ee_next: np.ndarray, contact_next: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hindsight touch target of every frame of one episode: where the tip will first be in contact,
    relative to where it is now. For frame t, t* is the first t* >= t whose next control cycle is in contact
    (contact_next[t*] = 1, the F/T heuristic's label); the target is ee_next[t*] - ee[t] (m, world axes) and
    valid = 1; frames after an episode's last contact have no target (0, valid 0). Only the robot's own
    records (tip positions, the F/T contact label) go in: self-supervised, no simulator ground truth. The
    box is where the peg touches, so a model that predicts this from the current frame must locate the box
    (and the hole a heuristic approach touches first) relative to the tip."""
    n = len(contact_next)
    offset = np.zeros((n, 3), np.float32)
    valid = np.zeros(n, np.float32)
    touch = -1
    for t in range(n - 1, -1, -1):
        if contact_next[t] > 0.5:
            touch = t
        if touch >= 0:
            offset[t] = ee_next[touch] - ee[t]
            valid[t] = 1.0
    return offset, valid


HOLE_REACHED_TOLERANCE = 0.002  # m: the tip within this of the hole's floor counts as at the bottom (the cell's)


def hole_targets(ee: np.ndarray, ee_next: np.ndarray, contact_next: np.ndarray, bottom_z: float,
                 tolerance: float = HOLE_REACHED_TOLERANCE) -> tuple[np.ndarray, np.ndarray]:
    """The hindsight hole target of every frame of one episode: where the robot's own insertion ended,
    relative to the tip now.

    The robot tells a completed insertion by itself: in a step t* whose next control cycle is in contact
    (contact_next[t*] = 1, the F/T heuristic's label) the tip is at the hole's floor, |ee_next[t*][2] -
    bottom_z| <= tolerance (the floor's height is the cell's fixture geometry, the same for every placement
    of the box, like the hole's depth; no other surface the tip can press on is at that height: the box top
    is 40 mm higher, the table beside the box 10 mm lower). The first such t* gives the hole's bottom, P =
    ee_next[t*] (m, world), and every frame t of the episode gets P - ee[t] (valid 1), before and after
    t*. Episodes that never get there have no target (0, valid 0). Only the robot's own records go in -
    tip positions, its F/T contact label, the fixture's height: no simulator ground truth. The tip is at
    most the clearance from the hole's axis at the bottom (1 mm at 2 mm clearance), so P is the hole's
    position to that precision; a model that predicts P - ee from the current frame must find the hole in
    the images."""
    n = len(contact_next)
    offset = np.zeros((n, 3), np.float32)
    valid = np.zeros(n, np.float32)
    ee_next = np.asarray(ee_next, np.float64).reshape(n, 3)
    reached = (np.asarray(contact_next).reshape(n) > 0.5) & (np.abs(ee_next[:, 2] - bottom_z) <= tolerance)
    hits = np.flatnonzero(reached)
    if hits.size:
        bottom = ee_next[hits[0]]
        offset[:] = (bottom - np.asarray(ee, np.float64).reshape(n, 3)).astype(np.float32)
        valid[:] = 1.0
    return offset, valid


def _required_features(height: int, width: int) -> dict[str, tuple[str, tuple | None]]:
    """feature -> (dtype, shape or None) that TrainingSamples needs, for images of height x width."""
    spec = schema.features(height)
    out: dict[str, tuple[str, tuple | None]] = {schema.RGB: ("video", (height, width, 3))}
    for key in (schema.STATE, schema.FORCE_TORQUE, schema.ACTION, schema.CONTACT_NEXT, schema.PARTNER):
        out[key] = (spec[key]["dtype"], tuple(spec[key]["shape"]))
    out[schema.DEPTH] = ("float32", (height, width, 1))
    out[schema.FLOW] = ("float32", (height, width, 2))
    out[schema.FLOW_MASK] = ("bool", (height, width, 1))
    return out


@dataclass(frozen=True)
class _EpisodeRef:
    """Where one episode's rows and frames are (plain data: pickled into workers)."""

    episode_index: int
    length: int
    start: int  # dataset_from_index
    stop: int  # dataset_to_index
    data_path: Path
    video_path: Path  # RGB
    video_range: tuple[float, float]  # (from_timestamp, to_timestamp)


class _Episode:
    """One episode decoded into memory."""

    __slots__ = ("ref", "index", "state", "ft", "action", "flow", "flow_mask", "contact", "partner",
                 "ee_next", "touch_offset", "has_touch", "hole_offset", "has_hole", "rgb", "depth", "tactile",
                 "nbytes")

    def nbytes_total(self) -> int:
        return sum(getattr(self, k).nbytes for k in ("index", "state", "ft", "action", "flow", "flow_mask",
                                                      "contact", "partner", "ee_next", "touch_offset",
                                                      "has_touch", "hole_offset", "has_hole", "rgb", "depth",
                                                      "tactile")
                   if getattr(self, k, None) is not None)


# uint8 -> float32 in [0, 1], computed by torch exactly as lerobot's reader computes it (x.float() / 255).
# Samples convert with this table in numpy: a per-sample torch op would start torch's intra-op threads,
# which costs milliseconds a sample on a busy machine (DataLoader workers run one thread anyway).
_U8_TO_UNIT = (torch.arange(256, dtype=torch.uint8).to(torch.float32) / 255).numpy()


def _t(array: np.ndarray) -> torch.Tensor:
    """A fresh tensor (own memory, writable) holding a copy of `array`."""
    return torch.from_numpy(np.array(array, copy=True, order="C"))


def _match_frames(decoded_ts: np.ndarray, query_ts: np.ndarray, path: Path) -> np.ndarray:
    """For every query timestamp, the position of the nearest decoded frame (lerobot's rule)."""
    if decoded_ts.size == 0:
        raise DatasetError(f"{path}: no frames could be decoded in [{query_ts.min():.4f}, {query_ts.max():.4f}] s; "
                           f"the video is shorter than its episode (re-create or re-pull the dataset)")
    order = np.argsort(decoded_ts, kind="stable")
    sorted_ts = decoded_ts[order]
    right = np.clip(np.searchsorted(sorted_ts, query_ts), 1, sorted_ts.size - 1) if sorted_ts.size > 1 else \
        np.zeros(query_ts.shape, dtype=np.int64)
    left = np.maximum(right - 1, 0)
    pick = np.where(np.abs(sorted_ts[left] - query_ts) <= np.abs(sorted_ts[right] - query_ts), left, right)
    error = np.abs(sorted_ts[pick] - query_ts)
    if (error >= TOLERANCE_S).any():
        worst = int(np.argmax(error))
        raise DatasetError(f"{path}: no decoded frame within {TOLERANCE_S} s of timestamp {query_ts[worst]:.4f} s "
                           f"(nearest {sorted_ts[pick[worst]]:.4f} s); the video does not match its episode's "
                           f"timestamps (re-create or re-pull the dataset)")
    return order[pick]


def _decode_pyav(path: Path, first: float, last: float, fmt: str) -> tuple[list[np.ndarray], np.ndarray]:
    """Frames (as ndarrays in `fmt`) and their timestamps from `first` to `last` s, decoding forward once."""
    import av

    frames, stamps = [], []
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        if first > 0:  # as lerobot does: nearest keyframe at or before `first`, with one frame of margin
            container.seek(round(first / stream.time_base) - 1, backward=True, any_frame=False, stream=stream)
        for frame in container.decode(stream):
            if frame.pts is None:
                continue
            ts = float(frame.pts * stream.time_base)
            if ts < first - 0.5:  # far before the range (after a seek to an earlier keyframe)
                continue
            frames.append(frame.to_ndarray(format=fmt))
            stamps.append(ts)
            if ts >= last:
                break
    return frames, np.asarray(stamps, dtype=np.float64)


def _decode_rgb(path: Path, query_ts: np.ndarray, video_range: tuple[float, float], backend: str) -> np.ndarray:
    """(n, 3, H, W) uint8 frames nearest to `query_ts`."""
    first, last = float(query_ts.min()), float(query_ts.max())
    if backend == "torchcodec":
        from torchcodec.decoders import VideoDecoder

        decoder = VideoDecoder(str(path), seek_mode="approximate", num_ffmpeg_threads=1)
        end = decoder.metadata.end_stream_seconds
        start = max(0.0, min(video_range[0], first))
        stop = min(max(video_range[1], last + 1e-3), end) if end is not None else max(video_range[1], last + 1e-3)
        batch = decoder.get_frames_played_in_range(start, stop)
        frames, stamps = batch.data, batch.pts_seconds.numpy().astype(np.float64)
        pick = _match_frames(stamps, query_ts, path)
        frames = frames.numpy()
        return frames if np.array_equal(pick, np.arange(len(frames))) else frames[pick]
    arrays, stamps = _decode_pyav(path, first, last, "rgb24")
    pick = _match_frames(stamps, query_ts, path)
    return np.ascontiguousarray(np.stack([arrays[i] for i in pick]).transpose(0, 3, 1, 2))


def _decode_depth(path: Path, query_ts: np.ndarray, depth_params: dict) -> np.ndarray:
    """(n, 1, H, W) float32 metres from a LeRobot depth video (the older vt layout), decoded and dequantized
    exactly as lerobot's reader does."""
    from lerobot.datasets.depth_utils import dequantize_depth

    arrays, stamps = _decode_pyav(path, float(query_ts.min()), float(query_ts.max()), "gray12le")
    pick = _match_frames(stamps, query_ts, path)
    codes = torch.from_numpy(np.stack([arrays[i] for i in pick])).unsqueeze(1)  # (n, 1, H, W) uint16
    return dequantize_depth(codes, output_unit="m", **depth_params).contiguous().numpy()


def _timed(fn, *args):
    started = time.perf_counter()
    result = fn(*args)
    return result, time.perf_counter() - started


def _default_backend() -> str:
    import importlib.util

    if importlib.util.find_spec("torchcodec") is None:
        return "pyav"
    try:
        from torchcodec.decoders import VideoDecoder  # noqa: F401  (needs FFmpeg's shared libraries)
    except Exception:  # torchcodec installed without usable FFmpeg libraries: lerobot falls back to PyAV too
        return "pyav"
    return "torchcodec"


class TrainingSamples(Dataset):
    """Training samples of a vt dataset, one per frame of the selected episodes.

    `root`: a vt LeRobot v3.0 dataset directory. `episodes`: episode indices to
    use (default all; e.g. one side of `episode_split`); samples are their
    frames in dataset order, so sample i is the i-th frame of the selected
    episodes (its dataset-wide index is the sample's `index`). `image_size`: if
    given, the dataset's images must be this many pixels square. `cache_mb`:
    bound on the decoded episodes each process keeps (at least one is always
    kept). `video_backend`: "auto" (torchcodec if usable, else PyAV),
    "torchcodec" or "pyav", for RGB. `decode_threads`: decode the video in a
    thread while the dense columns (depth, flow, mask) are read from parquet
    (the thread lives only during an episode load).

    A sample is a dict of tensors: rgb (3, H, W) float32 in [0, 1]; depth
    (1, H, W) float32 m; ft (32, 6); proprio (13,) = observation.state; action
    (3,); flow (2, H, W) (channels first: u columns right, v rows down, pixels);
    flow_mask (1, H, W) 0/1; contact_next (); ee_next (3,), the next frame's
    end-effector position in the same episode (the last frame: its own);
    touch_offset (3,) m and has_touch () 1/0, the hindsight touch target
    (:func:`touch_targets`: where the tip first touches from here on);
    hole_offset (3,) m and has_hole () 1/0, the hindsight hole target
    (:func:`hole_targets`: where the robot's own insertion of this episode
    ended, relative to the tip; `hole_bottom_z`: the height of the hole's floor);
    ft_partner (32, 6) and proprio_partner (13,) of frame label.misaligned_partner
    (this frame's own where there is none); has_partner () 1/0 (all float32);
    episode_index, index () int64. A dataset with observation.tactile adds
    tactile (2, 3, R, C) float32 N (pads, channels, taxel rows, columns) and
    tactile_partner, the partner frame's (the touch stream is haptic: it goes
    with F/T and proprioception in a misaligned pair).
    """

    def __init__(self, root: str | Path, episodes: Sequence[int] | None = None, *, image_size: int | None = None,
                 cache_mb: float = DEFAULT_CACHE_MB, video_backend: str = "auto", decode_threads: bool = True,
                 hole_bottom_z: float | None = None):
        from vtdata.cell.scene import HOLE_BOTTOM_Z

        self.root = Path(root)
        self.hole_bottom_z = float(HOLE_BOTTOM_Z if hole_bottom_z is None else hole_bottom_z)
        info = read_info(self.root)
        features = info.get("features") or {}
        if schema.LEGACY_DEPTH in features and schema.DEPTH not in features:
            raise DatasetError(f"{self.root} is a vt dataset of the older layout: depth is the video "
                               f"{schema.LEGACY_DEPTH} (stock LeRobot policies take it for an RGB camera), not "
                               f"the {schema.DEPTH} array; rewrite it with `vt label {self.root} --out NEW_DIR` "
                               f"(same labels, depth decoded once) or re-collect it with `vt collect`")
        missing = [k for k in (schema.RGB, schema.DEPTH, schema.FLOW, schema.FLOW_MASK, schema.STATE,
                               schema.FORCE_TORQUE, schema.ACTION, schema.CONTACT_NEXT, schema.PARTNER)
                   if k not in features]
        if missing:
            raise DatasetError(f"{self.root} is not a vt dataset: {self.root / 'meta' / 'info.json'} lacks the "
                               f"features {missing}; collect one with `vt collect` (or relabel an older vt "
                               f"dataset with `vt label`)")
        height, width = (int(v) for v in features[schema.RGB]["shape"][:2])
        for key, (dtype, shape) in _required_features(height, width).items():
            have_dtype, have_shape = features[key].get("dtype"), tuple(features[key].get("shape") or ())
            if have_dtype != dtype or (shape is not None and have_shape != shape):
                raise DatasetError(f"{self.root}: feature {key!r} is {have_dtype} {list(have_shape)}, vt's loader "
                                   f"needs {dtype} {list(shape or [])}; the dataset was not made by this version "
                                   f"of `vt collect` (re-collect it, or rewrite it with `vt label`)")
        if image_size is not None and (height, width) != (image_size, image_size):
            raise ValueError(f"{self.root} has {height}x{width} px images ({schema.RGB}); image_size={image_size} "
                             f"was asked for: pass image_size={height} or use a dataset collected with "
                             f"--image-size {image_size}")
        if video_backend not in VIDEO_BACKENDS:
            raise ValueError(f"unknown video_backend {video_backend!r}; choose one of: {', '.join(VIDEO_BACKENDS)}")
        if not cache_mb > 0:
            raise ValueError(f"cache_mb must be > 0, got {cache_mb!r}")
        self.image_size = (height, width)
        self.tactile_size = schema.tactile_size_of(features)
        self._small_columns = _SMALL_COLUMNS + ((schema.TACTILE,) if self.tactile_size else ())
        self.fps = int(info["fps"])
        self.cache_bytes = int(cache_mb * 2**20)
        self.decode_threads = bool(decode_threads)
        self.video_backend = _default_backend() if video_backend == "auto" else video_backend

        table = read_episodes(self.root)
        refs: dict[int, _EpisodeRef] = {}
        k = schema.RGB
        for ep in table.to_pylist():
            e = int(ep["episode_index"])
            try:
                data = self.root / info["data_path"].format(chunk_index=ep["data/chunk_index"],
                                                            file_index=ep["data/file_index"])
                video = self.root / info["video_path"].format(
                    video_key=k, chunk_index=ep[f"videos/{k}/chunk_index"], file_index=ep[f"videos/{k}/file_index"])
                video_range = (float(ep[f"videos/{k}/from_timestamp"]), float(ep[f"videos/{k}/to_timestamp"]))
            except KeyError as exc:
                raise DatasetError(f"{self.root}: meta/episodes lacks the column {exc.args[0]!r}; the dataset is "
                                   f"not a finalized LeRobot v3.0 video dataset (re-create or re-pull it)") from None
            refs[e] = _EpisodeRef(e, int(ep["length"]), int(ep["dataset_from_index"]), int(ep["dataset_to_index"]),
                                  data, video, video_range)
        self._refs = refs
        all_ids = sorted(refs)
        if episodes is None:
            chosen = all_ids
        else:
            chosen = sorted({int(e) for e in episodes})
            unknown = [e for e in chosen if e not in refs]
            if unknown:
                raise ValueError(f"episodes {unknown} are not in {self.root} (it has episodes "
                                 f"{all_ids[0]}..{all_ids[-1]})" if all_ids else f"{self.root} has no episodes")
        if not chosen:
            raise ValueError(f"no episodes selected from {self.root}")
        for e in chosen:
            ref = refs[e]
            for path in (ref.data_path, ref.video_path):
                if not path.is_file():
                    raise DatasetError(f"{path} is missing (episode {e}); the dataset is incomplete: re-pull or "
                                       f"re-create it")
        self.episodes: list[int] = chosen
        lengths = np.array([refs[e].length for e in chosen], dtype=np.int64)
        self.episode_starts = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)  # sample positions
        # Every episode's dataset index range, to find a partner frame's episode.
        by_start = sorted(all_ids, key=lambda e: refs[e].start)
        self._all_ids = np.array(by_start, dtype=np.int64)
        self._all_starts = np.array([refs[e].start for e in by_start], dtype=np.int64)
        self._reset_caches()

    # --- per-process state --------------------------------------------------------
    def _reset_caches(self) -> None:
        self._cache: OrderedDict[int, _Episode] = OrderedDict()
        self._cached_bytes = 0
        self._light: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()  # partner episodes' state, F/T
        self.stats = {"episode_loads": 0, "load_seconds": 0.0, "parquet_seconds": 0.0, "rgb_seconds": 0.0}

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for key in ("_cache", "_cached_bytes", "_light", "stats"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._reset_caches()

    # --- the Dataset protocol -----------------------------------------------------
    def __len__(self) -> int:
        return int(self.episode_starts[-1])

    def locate(self, i: int) -> tuple[int, int]:
        """(episode index, frame index within it) of sample i."""
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"sample {i} out of range for {n} samples")
        i = int(i) % n
        pos = int(np.searchsorted(self.episode_starts, i, side="right")) - 1
        return self.episodes[pos], i - int(self.episode_starts[pos])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        e, t = self.locate(i)
        ep = self._episode(e)
        partner = int(ep.partner[t])
        if partner >= 0:
            ft_p, state_p, tactile_p = self._frame_numeric(ep, partner)
        else:
            ft_p, state_p = ep.ft[t], ep.state[t]
            tactile_p = ep.tactile[t] if ep.tactile is not None else None
        sample = {
            "rgb": torch.from_numpy(_U8_TO_UNIT[ep.rgb[t]]),
            "depth": _t(ep.depth[t]),
            "ft": _t(ep.ft[t]),
            "proprio": _t(ep.state[t]),
            "action": _t(ep.action[t]),
            "flow": _t(ep.flow[t].transpose(2, 0, 1)),
            "flow_mask": torch.from_numpy(ep.flow_mask[t].transpose(2, 0, 1).astype(np.float32, order="C")),
            "contact_next": torch.tensor(float(ep.contact[t]), dtype=torch.float32),
            "ee_next": _t(ep.ee_next[t]),
            "touch_offset": _t(ep.touch_offset[t]),
            "has_touch": torch.tensor(float(ep.has_touch[t]), dtype=torch.float32),
            "hole_offset": _t(ep.hole_offset[t]),
            "has_hole": torch.tensor(float(ep.has_hole[t]), dtype=torch.float32),
            "ft_partner": _t(ft_p),
            "proprio_partner": _t(state_p),
            "has_partner": torch.tensor(float(partner >= 0), dtype=torch.float32),
            "episode_index": torch.tensor(e, dtype=torch.int64),
            "index": torch.tensor(int(ep.index[t]), dtype=torch.int64),
        }
        if ep.tactile is not None:
            sample["tactile"] = _t(ep.tactile[t])
            sample["tactile_partner"] = _t(tactile_p)
        return sample

    # --- episodes ------------------------------------------------------------------
    def _episode(self, e: int) -> _Episode:
        ep = self._cache.get(e)
        if ep is not None:
            self._cache.move_to_end(e)
            return ep
        ep = self._load(self._refs[e])
        self._cache[e] = ep
        self._cached_bytes += ep.nbytes
        while self._cached_bytes > self.cache_bytes and len(self._cache) > 1:
            _, old = self._cache.popitem(last=False)
            self._cached_bytes -= old.nbytes
        return ep

    def _read_rows(self, ref: _EpisodeRef, columns: Sequence[str]) -> dict[str, np.ndarray]:
        """The episode's rows of `columns` as flat numpy arrays, in frame order."""
        table = read_parquet_columns(ref.data_path, [*dict.fromkeys(["index", "episode_index", *columns])])
        if table.num_rows != ref.length:  # a file shared with other episodes: keep this one's rows
            import pyarrow.compute as pc

            table = table.filter(pc.equal(table.column("episode_index"), ref.episode_index))
        if table.num_rows != ref.length:
            raise DatasetError(f"{ref.data_path}: episode {ref.episode_index} has {table.num_rows} rows, "
                               f"meta/episodes says {ref.length}; the dataset is damaged (re-create or re-pull it)")
        arrays = {c: column_to_numpy(table.column(c)) for c in dict.fromkeys(["index", *columns])}
        order = np.argsort(arrays["index"], kind="stable")
        if not np.array_equal(arrays["index"][order], np.arange(ref.start, ref.stop)):
            raise DatasetError(f"{ref.data_path}: episode {ref.episode_index}'s index column is not "
                               f"{ref.start}..{ref.stop - 1} as meta/episodes says; the dataset is damaged")
        index = arrays["index"]
        if index.size > 1 and not (np.diff(index) > 0).all():  # rows out of frame order: sort them
            n = ref.length
            arrays = {c: a.reshape(n, -1)[order].reshape(a.shape) for c, a in arrays.items()}
        return arrays

    def _load(self, ref: _EpisodeRef) -> _Episode:
        started = time.perf_counter()
        h, w = self.image_size
        n = ref.length
        rows = self._read_rows(ref, self._small_columns)
        ts = rows["timestamp"].reshape(n).astype(np.float64)
        rgb_path, rgb_range = ref.video_path, ref.video_range
        rgb_job = (_decode_rgb, rgb_path, rgb_range[0] + ts, rgb_range, self.video_backend)
        dense_job = (self._read_rows, ref, _DENSE_COLUMNS)
        if self.decode_threads:
            # Arrow and the video decoder release the GIL: the dense columns' parquet decoding overlaps the
            # video's. The thread ends with the load (nothing to inherit on fork).
            with ThreadPoolExecutor(max_workers=1, thread_name_prefix="vt-load") as pool:
                rgb_f = pool.submit(_timed, *rgb_job)
                (dense, dense_s), (rgb, rgb_s) = _timed(*dense_job), rgb_f.result()
        else:
            (dense, dense_s), (rgb, rgb_s) = _timed(*dense_job), _timed(*rgb_job)
        rows.update(dense)
        ep = _Episode()
        ep.ref = ref
        ep.index = rows["index"]
        ep.state = rows[schema.STATE].reshape(n, -1).astype(np.float32, copy=False)
        ep.ft = rows[schema.FORCE_TORQUE].reshape(n, -1, 6).astype(np.float32, copy=False)
        ep.action = rows[schema.ACTION].reshape(n, -1).astype(np.float32, copy=False)
        ep.flow = rows[schema.FLOW].reshape(n, h, w, 2).astype(np.float32, copy=False)
        ep.flow_mask = rows[schema.FLOW_MASK].reshape(n, h, w, 1)
        ep.contact = rows[schema.CONTACT_NEXT].reshape(n).astype(np.float32)
        ep.partner = rows[schema.PARTNER].reshape(n).astype(np.int64, copy=False)
        ep.tactile = None
        if self.tactile_size is not None:
            ep.tactile = rows[schema.TACTILE].reshape(n, 2, 3, *self.tactile_size).astype(np.float32, copy=False)
        ee = ep.state[:, :3]
        ep.ee_next = np.concatenate([ee[1:], ee[-1:]]) if n else ee.copy()
        ep.touch_offset, ep.has_touch = touch_targets(ee, ep.ee_next, ep.contact)
        ep.hole_offset, ep.has_hole = hole_targets(ee, ep.ee_next, ep.contact, self.hole_bottom_z)
        ep.rgb = rgb
        ep.depth = np.ascontiguousarray(rows[schema.DEPTH].reshape(n, h, w, 1).transpose(0, 3, 1, 2), np.float32)
        if tuple(rgb.shape) != (n, 3, h, w):
            raise DatasetError(f"{rgb_path}: decoded frames are {tuple(rgb.shape[1:])}, the dataset's features "
                               f"say {(3, h, w)}; the video does not match meta/info.json")
        ep.nbytes = ep.nbytes_total()
        s = self.stats
        s["episode_loads"] += 1
        s["load_seconds"] += time.perf_counter() - started
        s["parquet_seconds"] += dense_s
        s["rgb_seconds"] += rgb_s
        return ep

    def _frame_numeric(self, ep: _Episode, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(F/T window, state, tactile or None) of the frame with dataset index `index`."""
        ref = ep.ref
        if ref.start <= index < ref.stop:
            i = index - ref.start
            return ep.ft[i], ep.state[i], (ep.tactile[i] if ep.tactile is not None else None)
        pos = int(np.searchsorted(self._all_starts, index, side="right")) - 1
        other = self._refs[int(self._all_ids[pos])] if pos >= 0 else None
        if other is None or not other.start <= index < other.stop:
            raise DatasetError(f"{self.root}: episode {ref.episode_index} names partner frame {index}, which is in "
                               f"no episode; relabel the dataset with `vt label`")
        i = index - other.start
        cached = self._cache.get(other.episode_index)
        if cached is not None:
            return cached.ft[i], cached.state[i], (cached.tactile[i] if cached.tactile is not None else None)
        light = self._light.get(other.episode_index)
        if light is None:
            columns = (schema.FORCE_TORQUE, schema.STATE) + ((schema.TACTILE,) if self.tactile_size else ())
            rows = self._read_rows(other, columns)
            tactile = rows[schema.TACTILE].reshape(other.length, 2, 3, *self.tactile_size).astype(
                np.float32, copy=False) if self.tactile_size else None
            light = (rows[schema.FORCE_TORQUE].reshape(other.length, -1, 6).astype(np.float32, copy=False),
                     rows[schema.STATE].reshape(other.length, -1).astype(np.float32, copy=False), tactile)
            self._light[other.episode_index] = light
            while len(self._light) > 16:
                self._light.popitem(last=False)
        return light[0][i], light[1][i], (light[2][i] if light[2] is not None else None)

    def cached_episodes(self) -> list[int]:
        """Episodes this process holds decoded, least recently used first."""
        return list(self._cache)


def read_parquet_columns(path: Path, columns: Sequence[str]):
    """Read only `columns` of a parquet file, with vt's error for damaged files."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path, columns=list(columns))
    except (OSError, pa.ArrowInvalid) as exc:
        if "No match for FieldRef" in str(exc) or "not found" in str(exc).lower():
            raise DatasetError(f"{path} lacks some of the columns {list(columns)}: {exc} (the data files do not "
                               f"match meta/info.json; re-create the dataset)") from None
        return read_parquet(path)  # raises DatasetError with vt's message for a damaged file


def _depth_params(depth_info: dict) -> dict:
    """The dequantization parameters lerobot's reader uses for this depth feature."""
    from lerobot.configs.video import DepthEncoderConfig

    config = DepthEncoderConfig.from_video_info(depth_info)
    return {"depth_min": float(config.depth_min), "depth_max": float(config.depth_max),
            "shift": float(config.shift), "use_log": bool(config.use_log)}


def _check_whole(name: str, value, low: int) -> int:
    if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= low):
        raise ValueError(f"{name} must be a whole number >= {low}, got {value!r}")
    return int(value)


def _block_frames(starts: np.ndarray, positions: np.ndarray, block_episodes: int, shuffle: bool,
                  rng: np.random.Generator) -> np.ndarray:
    """The frames of the episodes at `positions`, taken `block_episodes` at a time, shuffled within a block."""
    parts = []
    for b in range(0, len(positions), block_episodes):
        block = np.concatenate([np.arange(starts[p], starts[p + 1]) for p in positions[b:b + block_episodes]])
        if shuffle:
            rng.shuffle(block)
        parts.append(block)
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


class EpisodeBlockSampler(Sampler[int]):
    """A shuffling sampler that keeps decoding cheap: episodes in random order, taken `block_episodes` at a
    time, and the frames of each block in random order.

    Each episode is decoded once per epoch in the main process (num_workers=0)
    as long as the cache holds `block_episodes` episodes. With DataLoader
    workers, use EpisodeBatchSampler instead (with this sampler every worker
    decodes every episode). `set_epoch(k)` changes the order; the order is a
    function of (seed, epoch) alone. shuffle=False gives the sequential order.
    """

    def __init__(self, samples: TrainingSamples, block_episodes: int = 4, *, shuffle: bool = True, seed: int = 0):
        self.starts = np.asarray(samples.episode_starts, dtype=np.int64)
        self.block_episodes = _check_whole("block_episodes", block_episodes, 1)
        self.shuffle = bool(shuffle)
        self.seed = _check_whole("seed", seed, 0)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return int(self.starts[-1])

    def __iter__(self) -> Iterator[int]:
        count = len(self.starts) - 1
        rng = np.random.default_rng([self.seed, self.epoch])
        order = rng.permutation(count) if self.shuffle else np.arange(count)
        yield from _block_frames(self.starts, order, self.block_episodes, self.shuffle, rng).tolist()


class EpisodeBatchSampler(Sampler[list[int]]):
    """A batch sampler for `DataLoader(batch_sampler=...)` that decodes every episode once per epoch, also
    with `num_workers` > 0.

    A DataLoader hands batch i to worker i % num_workers (in order, round
    robin). This sampler deals the (shuffled) episodes into `num_workers`
    streams of about equal frame counts and makes batch i from stream
    i % num_workers, so each worker only ever reads its own stream's episodes;
    within a stream, frames are shuffled within blocks of `block_episodes`
    episodes (each worker's cache should hold that many). When one stream runs
    out before the others (at the end of an epoch) its turns go to the others,
    so a few tail episodes may be decoded by two workers. Pass the DataLoader's
    num_workers (0 or 1: one stream). drop_last drops each stream's last
    incomplete batch. `set_epoch(k)` reshuffles; the order depends on
    (seed, epoch, num_workers) alone.
    """

    def __init__(self, samples: TrainingSamples, batch_size: int, *, num_workers: int = 0, shuffle: bool = True,
                 block_episodes: int = 4, seed: int = 0, drop_last: bool = False):
        self.starts = np.asarray(samples.episode_starts, dtype=np.int64)
        self.batch_size = _check_whole("batch_size", batch_size, 1)
        self.streams = max(1, _check_whole("num_workers", num_workers, 0))
        self.block_episodes = _check_whole("block_episodes", block_episodes, 1)
        self.shuffle = bool(shuffle)
        self.seed = _check_whole("seed", seed, 0)
        self.drop_last = bool(drop_last)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def _stream_batches(self) -> list[list[list[int]]]:
        count = len(self.starts) - 1
        rng = np.random.default_rng([self.seed, self.epoch, self.streams])
        order = rng.permutation(count) if self.shuffle else np.arange(count)
        sizes = np.diff(self.starts)
        members: list[list[int]] = [[] for _ in range(self.streams)]
        totals = [0] * self.streams
        for p in order.tolist():  # deal each episode to the stream with the fewest frames so far
            k = int(np.argmin(totals))
            members[k].append(p)
            totals[k] += int(sizes[p])
        out = []
        for positions in members:
            frames = _block_frames(self.starts, np.asarray(positions, dtype=np.int64), self.block_episodes,
                                   self.shuffle, rng).tolist()
            batches = [frames[i:i + self.batch_size] for i in range(0, len(frames), self.batch_size)]
            if self.drop_last and batches and len(batches[-1]) < self.batch_size:
                batches.pop()
            out.append(batches)
        return out

    def __iter__(self) -> Iterator[list[int]]:
        streams = [list(reversed(b)) for b in self._stream_batches()]
        turn = 0
        while any(streams):
            k = turn % self.streams
            if not streams[k]:  # this stream is done: give its turn to the stream with most batches left
                k = max(range(self.streams), key=lambda j: len(streams[j]))
            yield streams[k].pop()
            turn += 1

    def __len__(self) -> int:
        return sum(len(b) for b in self._stream_batches())


def episode_split(root: str | Path, val_fraction: float, seed: int = 0) -> tuple[list[int], list[int]]:
    """(train episode indices, validation episode indices): a deterministic split by episode, never by frame.

    The two lists are sorted, disjoint and together cover every episode of `root`.
    The validation side has round(val_fraction * episodes) episodes, at least one
    when val_fraction > 0, and the train side keeps at least one; which episodes
    depends only on the dataset's episode indices, val_fraction and seed.
    """
    try:
        val_fraction = float(val_fraction)
    except (TypeError, ValueError):
        raise ValueError(f"val_fraction must be a number in [0, 1), got {val_fraction!r}") from None
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed must be a whole number >= 0, got {seed!r}")
    read_info(root)
    ids = sorted(int(e) for e in read_episodes(Path(root)).column("episode_index").to_pylist())
    n = len(ids)
    n_val = int(round(val_fraction * n))
    if val_fraction > 0:
        if n < 2:
            raise ValueError(f"{root} has {n} episode(s): a validation split needs at least 2")
        n_val = min(max(n_val, 1), n - 1)
    perm = np.random.default_rng([int(seed), 0x5EED]).permutation(n)
    val = sorted(ids[i] for i in perm[:n_val])
    chosen = set(val)
    return [e for e in ids if e not in chosen], val
