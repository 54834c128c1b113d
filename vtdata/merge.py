"""Merging LeRobot v3.0 datasets at the file level, and (re)computing the labels that need no simulation.

lerobot 0.6.1's own aggregate crashes on >= 2-D array features (the F/T window,
the flow field), so vt merges datasets itself: every output episode gets its own
data file and its own video file per camera (video files are hard-linked or
copied, never re-encoded), the per-frame index columns are rewritten, the episode
metadata is re-indexed, the tasks are re-mapped and the stats re-aggregated with
lerobot's own functions. The same pass recomputes the F/T contact label and the
misaligned partners from their parameters, so `vt label` is a merge of one
dataset with new parameters. It also brings a dataset of an older vt layout to
the current one: a depth video (observation.images.front_depth) becomes the
observation.depth array (decoded as lerobot decodes it), a uint8 flow mask a
bool one, and the "vt" block of meta/info.json moves to meta/vt.json.

The output is built in a temporary sibling directory and swapped in atomically:
a reader sees the old dataset or the new one, never half of one. The temporary
folder is locked while it is built; the next merge into the same output removes
those that killed merges left (never a live one's).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import hashlib
import json
import os
import shutil
import uuid
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from vtdata import schema
from vtdata.files import lock_dir, pause_point, remove_stale_temp_dirs
from vtdata.labels import AlignmentParams, ContactParams, contact_from_ft, contact_next, misaligned_partners

CODEBASE_VERSION = "v3.0"
DENSE_LABELS_FILE = "vt_dense_labels.npz"  # beside a collection shard: depth, flow and mask, (T, ...) arrays
VT_META_FILE = "meta/vt.json"  # vt's provenance block (lerobot warns about unknown keys in info.json)
CHUNK_SIZE = 1000  # files per chunk folder, LeRobot's default
RELABELED = (schema.CONTACT_NEXT, schema.PARTNER, schema.PARTNER_SHIFT)


class DatasetError(ValueError):
    """A directory that is not a usable vt/LeRobot dataset; the message says why and what to do."""


def read_info(root: Path) -> dict:
    """meta/info.json of a LeRobot v3.0 dataset; errors name the problem and the fix."""
    from vtdata.store import read_info as read_info_json

    if not Path(root).is_dir():
        raise DatasetError(f"{root} is not a directory")
    info = read_info_json(root)
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise DatasetError(f"{root} has LeRobot codebase_version {version!r}; vt reads {CODEBASE_VERSION!r} "
                           f"(convert it with lerobot's conversion script first)")
    return info


def read_parquet(path: Path) -> pa.Table:
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise DatasetError(f"cannot read {path}: {exc} (a truncated or damaged file; re-create or re-pull "
                           f"the dataset)") from None


def read_episodes(root: Path) -> pa.Table:
    files = sorted((Path(root) / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        raise DatasetError(f"{root} is not a finalized LeRobot dataset: meta/episodes/ has no parquet file")
    table = pa.concat_tables([read_parquet(f) for f in files])
    return table.sort_by("episode_index")


def column_to_numpy(column: pa.ChunkedArray) -> np.ndarray:
    """A fixed-shape array column (HF datasets' ArrayND extension or nested lists) as one flat numpy array."""
    array = column.combine_chunks()
    if isinstance(array, pa.ExtensionArray):
        array = array.storage
    while pa.types.is_list(array.type) or pa.types.is_fixed_size_list(array.type) \
            or pa.types.is_large_list(array.type):
        array = array.flatten()
    return array.to_numpy(zero_copy_only=False)


def _episode_stats(row: dict) -> dict[str, dict[str, np.ndarray]]:
    stats: dict[str, dict[str, np.ndarray]] = {}
    for key, value in row.items():
        if key.startswith("stats/") and value is not None:
            _, feature, stat = key.split("/", 2)
            stats.setdefault(feature, {})[stat] = np.asarray(value)
    return stats


def nested_list_array(values: np.ndarray) -> pa.Array:
    """(T, d1, ..., dk) numpy -> a T-long arrow array of nested lists (HF datasets' ArrayND storage)."""
    array = pa.array(np.ascontiguousarray(values).reshape(-1))
    for size in reversed(values.shape[1:]):
        count = len(array) // size
        array = pa.ListArray.from_arrays(pa.array(np.arange(count + 1, dtype=np.int32) * size), array)
    return array


def _relabel(table: pa.Table, partner: np.ndarray, shift: np.ndarray, contact: ContactParams) -> tuple[dict, dict]:
    """The label columns of one episode's rows that need no simulation, as numpy arrays."""
    n = table.num_rows
    windows = column_to_numpy(table.column(schema.FORCE_TORQUE)).reshape(n, -1, 6)
    detected = contact_next(contact_from_ft(windows, contact))
    return {
        schema.CONTACT_NEXT: detected.astype(bool).reshape(n, 1),
        schema.PARTNER: partner.astype(np.int64).reshape(n, 1),
        schema.PARTNER_SHIFT: shift.astype(np.int64).reshape(n, 1),
    }


DENSE_STATS_STRIDE = 4


def _stats_view(labels: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The label arrays stats are computed on: the dense (H, W, c) fields on every 4th pixel in
    each direction (as lerobot samples images for their stats; exact stats of 16k values a frame
    cost 2 ms a frame), the rest whole."""
    return {k: v[:, ::DENSE_STATS_STRIDE, ::DENSE_STATS_STRIDE] if v.ndim == 4 else v for k, v in labels.items()}


def _put_columns(table: pa.Table, arrays: dict[str, np.ndarray], hf_schema: pa.Schema) -> pa.Table:
    """Set (or add) columns from numpy arrays, typed as the target schema says."""
    for key, values in arrays.items():
        field = hf_schema.field(key)
        if values.ndim <= 2 and values.shape[1:] in ((), (1,)):
            column = pa.array(values.reshape(-1), field.type)
        else:
            storage = nested_list_array(values)
            column = pa.ExtensionArray.from_storage(field.type, storage) if isinstance(
                field.type, pa.ExtensionType) else storage.cast(field.type)
        if key in table.column_names:
            table = table.set_column(table.schema.get_field_index(key), field, column)
        else:
            table = table.append_column(field, column)
    return table


def _set(table: pa.Table, name: str, values: np.ndarray) -> pa.Table:
    i = table.schema.get_field_index(name)
    return table.set_column(i, table.schema.field(name), pa.array(values, table.schema.field(name).type))


def _link_videos(src: Path, info: dict, ep: dict, out: Path, video_keys: list[str], chunk: int, file: int) -> None:
    for key in video_keys:
        src_video = src / info["video_path"].format(video_key=key, chunk_index=ep[f"videos/{key}/chunk_index"],
                                                    file_index=ep[f"videos/{key}/file_index"])
        _link_or_copy(src_video, out / info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file))


def _link_or_copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _plan_tips(plan: list) -> np.ndarray:
    """(N, 3) end-effector positions (observation.state[:3]) of the planned episodes, in plan order."""
    from vtdata.loader import read_parquet_columns

    parts, tables = [], {}
    for src, info, ep in plan:
        data_file = src / info["data_path"].format(chunk_index=ep["data/chunk_index"], file_index=ep["data/file_index"])
        if data_file not in tables:
            tables.clear()
            tables[data_file] = read_parquet_columns(data_file, ["index", "episode_index", schema.STATE])
        table = tables[data_file]
        table = table.filter(pc.equal(table.column("episode_index"), ep["episode_index"]))
        order = np.argsort(column_to_numpy(table.column("index")), kind="stable")
        state = column_to_numpy(table.column(schema.STATE)).reshape(table.num_rows, -1)[order]
        parts.append(state[:, :3])
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def merge_datasets(sources: list[Path], out: Path, *, contact: ContactParams = ContactParams(),
                   alignment: AlignmentParams = AlignmentParams(), vt_meta: dict | None = None,
                   replace: bool = False, tasks: list[str] | None = None,
                   episode_cache: Path | None = None) -> dict:
    """Merge `sources` (LeRobot v3.0 datasets with this project's schema) into `out`, in order.

    Returns {"episodes": n, "frames": n}. `replace` allows swapping out an existing
    `out` (used when a collection publishes progress); otherwise an existing `out` is
    an error and nothing is touched. `tasks` fixes the task list (and so every
    task_index); by default the sources' task lists, in order of first appearance.
    `episode_cache`: a folder where each processed output episode is kept, keyed by
    its source, position and label parameters, so that merging the same episodes
    again (a collection publishing its progress) only links the files.
    """
    out = Path(out)
    if out.exists() and not replace:
        raise DatasetError(f"{out} exists; choose another output directory (nothing was overwritten)")
    if not sources:
        raise DatasetError("nothing to merge: no source datasets")
    infos = [read_info(src) for src in sources]
    features = _output_features(infos[0]["features"])
    for src, info in zip(sources, infos):
        theirs = _output_features(info["features"])
        if theirs != features or info["fps"] != infos[0]["fps"]:
            differ = sorted(k for k in set(theirs) | set(features) if theirs.get(k) != features.get(k))
            what = (f"fps {info['fps']} against {infos[0]['fps']}" if info["fps"] != infos[0]["fps"] else
                    "features " + ", ".join(f"{k} ({_feature_difference(features.get(k), theirs.get(k))})"
                                            for k in differ))
            raise DatasetError(f"{src} differs from {sources[0]} in {what}; only datasets of one schema merge "
                               f"(a dataset collected by an older vt: collect it again with this one)")
        missing = [k for k in RELABELED if k not in info["features"]]
        if missing:
            raise DatasetError(f"{src} lacks the vt label columns {missing}: it is not a vt dataset")
        dense_missing = [k for k in schema.DENSE_COLUMNS if k not in info["features"]
                         and not (k == schema.DEPTH and schema.LEGACY_DEPTH in info["features"])]
        if dense_missing and not (src / DENSE_LABELS_FILE).is_file():
            raise DatasetError(f"{src} has neither the {dense_missing} columns nor {DENSE_LABELS_FILE}")
    video_keys = [k for k, f in features.items() if f["dtype"] == "video"]
    hf_schema = _hf_schema(features)

    # Plan: every source episode in order, with its rows' location.
    plan = []
    for src, info in zip(sources, infos):
        episodes = read_episodes(src).to_pylist()
        file_counts: dict[tuple, int] = {}
        for ep in episodes:
            for key in video_keys:
                loc = (key, ep[f"videos/{key}/chunk_index"], ep[f"videos/{key}/file_index"])
                file_counts[loc] = file_counts.get(loc, 0) + 1
        for ep in episodes:
            for key in video_keys:
                loc = (key, ep[f"videos/{key}/chunk_index"], ep[f"videos/{key}/file_index"])
                if file_counts[loc] != 1 or ep[f"videos/{key}/from_timestamp"] != 0:
                    raise DatasetError(f"{src}: episode {ep['episode_index']} shares a video file with other "
                                       f"episodes; vt merges datasets with one video file per episode (as vt "
                                       f"collect writes them)")
            plan.append((src, info, ep))

    lengths = [int(ep["length"]) for _, _, ep in plan]
    tips = _plan_tips(plan) if alignment.min_distance_mm > 0 else None
    partners, shifts = misaligned_partners(lengths, alignment, episode_indices=list(range(len(plan))), tips=tips)
    found_tasks = {t for _, _, ep in plan for t in ep["tasks"]}
    if tasks is None:  # the sources' own task lists, in order of first appearance
        tasks = []
        for src in sources:
            table = pd.read_parquet(src / "meta" / "tasks.parquet").sort_values("task_index")
            tasks.extend(t for t in table.index if t not in tasks)
    tasks = list(tasks)
    if found_tasks - set(tasks):
        raise DatasetError(f"tasks {sorted(found_tasks - set(tasks))} are not in the given task list")
    task_index = {t: i for i, t in enumerate(tasks)}
    params_key = json.dumps([tasks, asdict(contact), asdict(alignment)])
    if episode_cache is not None:
        Path(episode_cache).mkdir(parents=True, exist_ok=True)

    from lerobot.datasets.compute_stats import compute_episode_stats

    for pattern in (f".{out.name}.tmp-*", f".{out.name}.old-*"):
        remove_stale_temp_dirs(out.parent, pattern)  # what killed merges left
    tmp = out.parent / f".{out.name}.tmp-{uuid.uuid4().hex[:8]}"
    tmp.mkdir(parents=True)
    in_use = lock_dir(tmp)
    try:
        data_cache: dict[Path, pa.Table] = {}
        rows, all_stats = [], []
        offset = 0
        for k, (src, info, ep) in enumerate(plan):
            chunk, file = divmod(k, CHUNK_SIZE)
            n = int(ep["length"])
            dst = tmp / info["data_path"].format(chunk_index=chunk, file_index=file)
            cached = None
            if episode_cache is not None:
                key = hashlib.sha1(json.dumps([str(Path(src).resolve()), ep["episode_index"], k, offset,
                                               params_key]).encode()).hexdigest()[:16]
                cached = Path(episode_cache) / f"{k:06d}-{key}"
                if (cached.with_suffix(".json")).is_file():
                    _link_or_copy(cached.with_suffix(".parquet"), dst)
                    row = json.loads(cached.with_suffix(".json").read_text())
                    _link_videos(src, info, ep, tmp, video_keys, chunk, file)
                    rows.append(row)
                    all_stats.append(_episode_stats(row))
                    offset += n
                    continue
            data_file = src / info["data_path"].format(chunk_index=ep["data/chunk_index"],
                                                       file_index=ep["data/file_index"])
            if data_file not in data_cache:
                data_cache.clear()  # sources are read file by file, in order
                data_cache[data_file] = read_parquet(data_file)
            table = data_cache[data_file]
            table = table.filter(pc.equal(table.column("episode_index"), ep["episode_index"]))
            n = table.num_rows
            if n != ep["length"]:
                raise DatasetError(f"{data_file}: episode {ep['episode_index']} has {n} rows, its metadata says "
                                   f"{ep['length']}; the dataset is damaged")
            src_tasks = pd.read_parquet(src / "meta" / "tasks.parquet")
            src_task_names = {int(i): t for t, i in zip(src_tasks.index, src_tasks["task_index"])}
            new_task = np.array([task_index[src_task_names[int(i)]] for i in table.column("task_index").to_numpy()])
            arrays = {
                "index": np.arange(offset, offset + n, dtype=np.int64),
                "episode_index": np.full(n, k, dtype=np.int64),
                "task_index": new_task.astype(np.int64),
            }
            labels = _relabel(table, partners[offset:offset + n], shifts[offset:offset + n], contact)
            if (src / DENSE_LABELS_FILE).is_file() and schema.FLOW not in info["features"]:
                with np.load(src / DENSE_LABELS_FILE) as dense:
                    labels.update({key: dense[key] for key in schema.DENSE_COLUMNS})
            labels.update(_upgraded_columns(src, info, ep, table, features))
            table = _put_columns(table, {**arrays, **labels}, hf_schema)
            table = table.select(hf_schema.names).cast(hf_schema)
            dst.parent.mkdir(parents=True, exist_ok=True)
            # zstd without dictionaries: the flow field (mostly zeros) writes 2.5x faster and
            # takes 40 % less space than pyarrow's defaults.
            pq.write_table(table, dst, compression="zstd", compression_level=1, use_dictionary=False)

            dropped = [k for k in info["features"] if k not in features]  # an old layout's depth video
            row = {k: v for k, v in ep.items()
                   if not any(k.startswith(f"{prefix}/{old}/") for old in dropped for prefix in ("videos", "stats"))}
            _link_videos(src, info, ep, tmp, video_keys, chunk, file)
            for key in video_keys:
                row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"] = chunk, file
            label_stats = compute_episode_stats(_stats_view(labels), {key: features[key] for key in labels})
            for feature, values in label_stats.items():
                for stat, value in values.items():
                    row[f"stats/{feature}/{stat}"] = np.asarray(value).tolist()
            row.update({"episode_index": k, "data/chunk_index": chunk, "data/file_index": file,
                        "dataset_from_index": offset, "dataset_to_index": offset + n,
                        "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
            if cached is not None:
                _link_or_copy(dst, cached.with_suffix(".parquet"))
                tmp_json = cached.with_suffix(".json.tmp")
                tmp_json.write_text(json.dumps(row))
                os.rename(tmp_json, cached.with_suffix(".json"))
            rows.append(row)
            all_stats.append(_episode_stats(row))
            offset += n

        episodes_path = tmp / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
        episodes_path.parent.mkdir(parents=True, exist_ok=True)
        source_schema = read_episodes(sources[0]).schema
        source_schema = pa.schema([f for f in source_schema if f.name in rows[0]], metadata=source_schema.metadata)
        pq.write_table(pa.Table.from_pylist(rows, schema=_episodes_schema(source_schema, rows[0])), episodes_path)

        from lerobot.datasets.compute_stats import aggregate_stats
        from lerobot.datasets.io_utils import write_stats, write_tasks

        # lerobot aggregates over a set of keys: sort them, or equal datasets differ in content hash.
        write_stats(dict(sorted(aggregate_stats(all_stats).items())), tmp)
        write_tasks(pd.DataFrame({"task_index": list(range(len(tasks)))}, index=pd.Index(tasks, name="task")), tmp)
        info = dict(infos[0])
        info["features"] = {k: {**f, "shape": list(f["shape"])} for k, f in features.items()}
        info.update(total_episodes=len(plan), total_frames=offset, total_tasks=len(tasks),
                    splits={"train": f"0:{len(plan)}"})
        vt = dict(info.pop("vt", None) or {})
        vt.update(vt_meta or {})
        vt["labels"] = {"contact": asdict(contact), "alignment": asdict(alignment)}
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4))
        (tmp / VT_META_FILE).write_text(json.dumps(vt, indent=4))
        pause_point("merge.built")
        if replace:
            swap_into_place(tmp, out)
        elif not _rename_noreplace(tmp, out):
            raise DatasetError(f"{out} appeared while the merge was running (another run writes it?); the merge "
                               f"was not published and nothing was overwritten")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        in_use.release()
    return {"episodes": len(plan), "frames": offset}


def _feature_difference(a: dict | None, b: dict | None) -> str:
    if a is None or b is None:
        return "only in the first" if b is None else "only in this one"
    keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    return ", ".join(f"{k}: {a.get(k)!r} / {b.get(k)!r}" if k != "description" else "its description (what it "
                     "means)" for k in keys)


def _output_features(source: dict) -> dict:
    """The source's features (shapes as tuples) plus the dense columns a collection shard keeps beside it,
    in the current layout: an old dataset's depth video becomes the depth array, its uint8 mask a bool one."""
    out = {k: {**f, "shape": tuple(f["shape"])} for k, f in source.items() if k != schema.LEGACY_DEPTH}
    size = out[schema.RGB]["shape"][0] if schema.RGB in out else None
    if size is None:
        return out
    current = schema.features(size)
    for key in schema.DENSE_COLUMNS:
        if key not in out or (key == schema.FLOW_MASK and out[key]["dtype"] != current[key]["dtype"]):
            out[key] = {**current[key], "shape": tuple(current[key]["shape"])}
    order = list(current) + [k for k in out if k not in current]  # the schema's order, then the rest
    return {k: out[k] for k in order if k in out}


def _upgraded_columns(src: Path, info: dict, ep: dict, table: pa.Table, features: dict) -> dict[str, np.ndarray]:
    """The columns of one episode of an older vt layout, in the current one (nothing for a current dataset):
    depth decoded from the depth video as lerobot's reader decodes it (metres), a uint8 mask as bool."""
    out: dict[str, np.ndarray] = {}
    n = table.num_rows
    size = int(features[schema.RGB]["shape"][0])
    if schema.LEGACY_DEPTH in info["features"] and schema.DEPTH not in info["features"]:
        from vtdata.loader import _decode_depth, _depth_params

        key = schema.LEGACY_DEPTH
        video = src / info["video_path"].format(video_key=key, chunk_index=ep[f"videos/{key}/chunk_index"],
                                                file_index=ep[f"videos/{key}/file_index"])
        ts = float(ep[f"videos/{key}/from_timestamp"]) + column_to_numpy(table.column("timestamp")).astype(np.float64)
        depth = _decode_depth(video, ts, _depth_params(info["features"][key].get("info") or {}))
        out[schema.DEPTH] = depth.reshape(n, size, size, 1).astype(np.float32)
    mask = info["features"].get(schema.FLOW_MASK)
    if mask is not None and mask["dtype"] != features[schema.FLOW_MASK]["dtype"]:
        out[schema.FLOW_MASK] = column_to_numpy(table.column(schema.FLOW_MASK)).reshape(n, size, size, 1) != 0
    return out


def _hf_schema(features: dict) -> pa.Schema:
    """The arrow schema (with HF datasets' metadata) lerobot would give these features' data files."""
    from lerobot.datasets.feature_utils import get_hf_features_from_features

    return get_hf_features_from_features(features).arrow_schema


def _episodes_schema(source: pa.Schema, row: dict) -> pa.Schema:
    """The episodes table's schema: the source's, plus the stats columns of the dense labels."""
    fields = list(source)
    names = set(source.names)
    for key, value in row.items():
        if key not in names:
            depth = 0
            probe = value
            while isinstance(probe, list):
                depth, probe = depth + 1, probe[0] if probe else 0.0
            leaf = pa.int64() if isinstance(probe, int) and key.endswith("/count") else pa.float64()
            t = leaf
            for _ in range(depth):
                t = pa.list_(t)
            fields.append(pa.field(key, t))
    return pa.schema(fields, metadata=source.metadata)


_RENAME_NOREPLACE, _RENAME_EXCHANGE = 1, 2  # renameat2 flags (linux/fs.h)


def _renameat2(a: Path, b: Path, flags: int) -> int | None:
    """renameat2(AT_FDCWD, a, AT_FDCWD, b, flags): 0, the errno of a failure, or None where libc lacks it."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    at_fdcwd = -100
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return 0 if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), flags) == 0 else ctypes.get_errno()


def _renameat2_exchange(a: Path, b: Path) -> bool:
    """Atomically exchange two paths (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    return _renameat2(a, b, _RENAME_EXCHANGE) == 0


def _rename_noreplace(new: Path, target: Path) -> bool:
    """Rename `new` to `target` unless `target` exists (then False), atomically where renameat2 exists."""
    code = _renameat2(new, target, _RENAME_NOREPLACE)
    if code == 0:
        return True
    if code == errno.EEXIST:
        return False
    if code is not None and code not in (errno.EINVAL, errno.ENOSYS):
        raise OSError(code, os.strerror(code), str(target))
    if target.exists():
        return False
    os.rename(new, target)
    return True


def swap_into_place(new: Path, target: Path) -> None:
    """Make `new` visible at `target` atomically, discarding what was there."""
    if not target.exists():
        os.rename(new, target)
        return
    if _renameat2_exchange(new, target):
        shutil.rmtree(new, ignore_errors=True)  # `new` now holds the old contents
        return
    old = target.parent / f".{target.name}.old-{uuid.uuid4().hex[:8]}"
    os.rename(target, old)
    os.rename(new, target)
    shutil.rmtree(old, ignore_errors=True)
