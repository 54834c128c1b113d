"""`validate_dataset`: is a folder a usable vt dataset, and do its automatic labels make sense?

Six checks, each "ok", "warn" or "fail" with a one-line detail that carries the measured numbers:

- structure: a finalized LeRobot v3.0 dataset (vtdata.store.check_dataset_dir: readable parquet files,
  counts that agree), episode video spans as long as the episodes, and the stock LeRobotDataset opens
  it and decodes its first and last frames, each feature with the dtype and shape info.json implies
  (vtdata.schema.stock_load).
- schema: every feature of vtdata.schema.features(image size) with its dtype and shape, in info.json
  and as a data column; the `vt` block (meta/vt.json; info.json in older datasets: config, code_version,
  label parameters, camera intrinsics and extrinsics). Extra features are allowed.
- values: no NaN/inf in any floating column; |action| within the cell's bound; the F/T window
  shape; timestamp = frame_index / fps; contiguous episode, frame and global indices.
- flow: three tests of the optical-flow label.
  photometric: on a bounded sample of frame pairs (t, t+1), warping frame t+1 back by the flow
  must explain frame t clearly better than zero flow on the valid pixels the flow moves by at least
  a pixel (ratio of labels.photometric_error with the flow to that with zero flow; median over
  pairs <= 0.8). The images are compared on luma: the videos store chroma at half resolution
  (yuv420p), and the codec smear of the colour channels hides the motion. The warp is
  nearest-neighbour, which cannot represent sub-pixel motion, so pixels moving less than 1 px are
  left out (see FLOW_MIN_PX); below about 128 px, where a 1 cm step moves the arm by less than a
  pixel, few pairs are left to judge and the test warns.
  tip: the flow on the peg near the tip's projection must match the image motion of the tip
  computed from observation.state and the recorded camera (any image size; median error <= 30 %).
  zero: the flow may not be zero everywhere while the tip moved >= 1 mm.
- contact: label.contact_next against truth.contact_next (accuracy >= 0.8; warns with no contact).
- pairs: misaligned partners in the frame's own episode, partner = index + shift, |shift| within the
  recorded min_shift..max_shift, >= 80 % of the frames with a partner (fewer only where the episodes
  are too short to have one); one aligned and one misaligned sample per such frame: 50/50.
"""

from __future__ import annotations

import contextlib
import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from vtdata import schema

__all__ = ["CHECKS", "Check", "Report", "validate_dataset", "format_report", "flow_photometric_ratio",
           "EpisodeData", "iter_episodes", "DEFAULT_MAX_PAIRS", "DEFAULT_PAIRS_PER_EPISODE"]

CHECKS = ("structure", "schema", "values", "flow", "contact", "pairs")
STATUSES = ("ok", "warn", "fail")

DEFAULT_MAX_PAIRS = 64  # frame pairs decoded for the photometric flow test, over the whole dataset
DEFAULT_PAIRS_PER_EPISODE = 4

# A pixel "moves" (for the photometric test) when |flow| >= 1 px. Nearest-neighbour warping rounds a
# 0.5-1 px flow to a whole pixel, an overshoot of up to 100 %; with the renderer's hard edges and the
# codec the zero-flow error is then as often the smaller one (median ratio 1.4 on a correct 96-px
# dataset, 0.81 on a correct 128-px one at a 0.5 px threshold; 0.32 at 1 px, 5.0 with wrong flow).
FLOW_MIN_PX = 1.0
FLOW_MIN_MOVING = 20  # moving pixels a pair needs to be judged photometrically
FLOW_MIN_PAIRS = 3  # judged pairs needed for a verdict
FLOW_MAX_RATIO = 0.8  # median photometric ratio (flow / zero flow) above this fails
TIP_MIN_MOTION_PX = 0.1  # projected tip motion a pair needs for the tip test
TIP_MIN_PIXELS = 3  # moving pixels near the tip a pair needs
TIP_MIN_PAIRS = 5
TIP_MAX_ERROR = 0.3  # median |flow near tip - tip motion| / |tip motion| above this fails
ZERO_MIN_TIP_MM = 1.0
ZERO_MAX_SHARE = 0.5  # share of moving-tip pairs with an all-zero flow above this fails
CONTACT_MIN_ACCURACY = 0.8
PAIRS_MIN_SHARE = 0.8
TIMESTAMP_TOL_S = 1e-4
LUMA = np.array([0.299, 0.587, 0.114])


# --- report -------------------------------------------------------------------------------
@dataclass
class Check:
    """One check: name, status ("ok" | "warn" | "fail"), a one-line detail, and the measured numbers."""

    name: str
    status: str
    detail: str
    numbers: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    @property
    def ok(self) -> bool:
        return self.status != "fail"


@dataclass
class Report:
    path: str
    checks: list[Check]
    episodes: int | None = None
    frames: int | None = None

    @property
    def ok(self) -> bool:
        """No check failed (warnings allowed)."""
        return all(c.status != "fail" for c in self.checks)

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.status == "fail"]

    @property
    def warnings(self) -> list[Check]:
        return [c for c in self.checks if c.status == "warn"]

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(f"no check {name!r}; the checks are {[c.name for c in self.checks]}")

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "ok": self.ok, "episodes": self.episodes, "frames": self.frames,
                "failed": [c.name for c in self.failed], "warnings": [c.name for c in self.warnings],
                "checks": [_plain(asdict(c)) for c in self.checks]}


def _plain(value):
    """numpy scalars and arrays, tuples -> plain JSON-able Python."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        value = float(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def format_report(report: Report) -> str:
    """The report as a plain-text table: one row per check, then the verdict."""
    size = []
    if report.episodes is not None:
        size.append(f"{report.episodes} episodes")
    if report.frames is not None:
        size.append(f"{report.frames} frames")
    lines = [f"vt dataset validation: {report.path}" + (f" ({', '.join(size)})" if size else "")]
    width = max([len("check")] + [len(c.name) for c in report.checks])
    lines.append(f"{'check'.ljust(width)}  status  detail")
    lines.append(f"{'-' * width}  ------  {'-' * 6}")
    for c in report.checks:
        status = c.status.upper() if c.status == "fail" else c.status
        lines.append(f"{c.name.ljust(width)}  {status.ljust(6)}  {c.detail}")
    if report.ok:
        verdict = "OK" + (f" ({len(report.warnings)} warning{'s' if len(report.warnings) != 1 else ''}: "
                          f"{', '.join(c.name for c in report.warnings)})" if report.warnings else "")
    else:
        verdict = f"FAILED: {', '.join(c.name for c in report.failed)}"
    lines.append(f"result: {verdict}")
    return "\n".join(lines)


# --- reading --------------------------------------------------------------------------------
@dataclass
class EpisodeData:
    """One episode's rows (a pyarrow table), or why they could not be read."""

    row: dict
    table: Any = None
    error: str | None = None

    @property
    def index(self) -> int:
        return int(self.row["episode_index"])

    @property
    def length(self) -> int:
        return int(self.row["length"])


def iter_episodes(root: Path, info: dict, rows: list[dict], columns: list[str] | None = None,
                  only: set[int] | None = None) -> Iterator[EpisodeData]:
    """Every episode's data rows, in the order of `rows` (meta/episodes), file by file.

    An unreadable data file yields EpisodeData with `error` set rather than raising. `only`: episode
    indices to read (the others are not yielded); `columns`: the columns to read (default: all).
    """
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    cached: tuple[Path, Any, str | None] | None = None
    for row in rows:
        if only is not None and int(row["episode_index"]) not in only:
            continue
        try:
            rel = info["data_path"].format(chunk_index=row["data/chunk_index"], file_index=row["data/file_index"])
        except (KeyError, IndexError, ValueError) as exc:
            yield EpisodeData(row, error=f"no data file location ({exc})")
            continue
        path = Path(root) / rel
        if cached is None or cached[0] != path:
            try:
                if columns is None:
                    table = pq.read_table(path)
                else:
                    present = set(pq.read_schema(path).names)
                    table = pq.read_table(path, columns=[c for c in columns if c in present])
                cached = (path, table, None)
            except Exception as exc:  # ArrowInvalid, OSError, ...
                cached = (path, None, f"{rel} is unreadable ({type(exc).__name__}: {exc})")
        _, table, error = cached
        if error is not None:
            yield EpisodeData(row, error=error)
            continue
        if "episode_index" in table.column_names:
            ep = table.filter(pc.equal(table.column("episode_index"), int(row["episode_index"])))
            if ep.num_rows == 0 and table.num_rows == int(row["length"]):
                ep = table  # a file of this episode alone whose episode_index column is wrong: values says so
        else:
            ep = table
        yield EpisodeData(row, table=ep)


def _column(table, name: str) -> np.ndarray:
    from vtdata.merge import column_to_numpy

    return column_to_numpy(table.column(name))


def _leaf_type(arrow_type):
    import pyarrow as pa

    t = arrow_type
    while True:
        if isinstance(t, pa.ExtensionType):
            t = t.storage_type
        elif pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t):
            t = t.value_type
        else:
            return t


_ARROW_LEAF = {"float32": "float", "float64": "double", "int64": "int64", "bool": "bool", "uint8": "uint8",
               "int32": "int32", "string": "string"}


# --- the checks -------------------------------------------------------------------------
def validate_dataset(path, *, max_pairs: int = DEFAULT_MAX_PAIRS,
                     pairs_per_episode: int = DEFAULT_PAIRS_PER_EPISODE, stock_load: bool = True) -> Report:
    """Run every check on the dataset folder `path`; never raises for a broken dataset (the report says).

    max_pairs / pairs_per_episode bound the frame pairs whose RGB is decoded for the photometric flow
    test (episodes are subsampled evenly when the bound is reached). stock_load=False skips opening
    the dataset with lerobot's LeRobotDataset (the slowest part of the structure check).
    """
    root = Path(path)
    if max_pairs < 1 or pairs_per_episode < 1:
        raise ValueError(f"max_pairs and pairs_per_episode must be >= 1, got {max_pairs}, {pairs_per_episode}")
    ctx = _Context(root)
    checks = [_structure(ctx, stock_load)]
    if ctx.info is None:
        why = "not run: the dataset cannot be read (see structure)"
        checks += [Check(name, "warn", why) for name in CHECKS[1:]]
        return Report(str(root), checks)
    checks.append(_guard("schema", _schema, ctx))
    if ctx.rows is None:
        why = "not run: meta/episodes cannot be read (see structure)"
        checks += [Check(name, "warn", why) for name in CHECKS[2:]]
        return Report(str(root), checks, episodes=ctx.info.get("total_episodes"), frames=ctx.info.get("total_frames"))
    try:
        _scan(ctx, max_pairs, pairs_per_episode)
    except Exception as exc:  # a bug or a damage the scan does not expect: say so, do not crash
        why = f"not run: reading the data failed ({type(exc).__name__}: {exc})"
        checks += [Check(name, "fail", why) for name in CHECKS[2:]]
        return Report(str(root), checks, episodes=len(ctx.rows), frames=ctx.info.get("total_frames"))
    for name, fn in (("values", _values), ("flow", _flow), ("contact", _contact), ("pairs", _pairs)):
        checks.append(_guard(name, fn, ctx))
    return Report(str(root), checks, episodes=len(ctx.rows), frames=sum(int(r["length"]) for r in ctx.rows))


def _guard(name: str, fn, ctx) -> Check:
    try:
        return fn(ctx)
    except Exception as exc:
        return Check(name, "fail", f"could not be checked: {type(exc).__name__}: {exc}")


def _worst(statuses) -> str:
    statuses = list(statuses)
    return "fail" if "fail" in statuses else "warn" if "warn" in statuses else "ok"


class _Context:
    """What the checks share: the metadata and, after _scan, the per-frame arrays."""

    def __init__(self, root: Path):
        self.root = root
        self.info: dict | None = None
        self.rows: list[dict] | None = None
        self.unreadable: list[int] = []  # episode indices whose data could not be read
        self.arrays: dict[str, np.ndarray] = {}
        self.episode_of: np.ndarray | None = None  # per frame: position of its episode in rows
        self.values: dict[str, Any] = {}
        self.flow: dict[str, Any] = {}

    @property
    def image_size(self) -> int | None:
        spec = (self.info or {}).get("features", {}).get(schema.RGB)
        try:
            return int(spec["shape"][0])
        except (TypeError, KeyError, IndexError, ValueError):
            size = ((self.info or {}).get("vt") or {}).get("config", {}).get("image_size")
            return int(size) if isinstance(size, int) else None

    @property
    def fps(self) -> float:
        return float((self.info or {}).get("fps") or schema.FPS)

    def alignment(self) -> tuple[dict, bool]:
        """(alignment params, whether they were recorded in info.json)."""
        from vtdata.labels import AlignmentParams

        recorded = (((self.info or {}).get("vt") or {}).get("labels") or {}).get("alignment")
        if isinstance(recorded, dict) and {"min_shift", "max_shift"} <= set(recorded):
            return recorded, True
        return asdict(AlignmentParams()), False


def _structure(ctx: _Context, stock_load: bool) -> Check:
    from vtdata.merge import read_episodes
    from vtdata.store import NotALeRobotDatasetError, check_dataset_dir, read_info

    root = ctx.root
    try:
        info = check_dataset_dir(root)
        problem = None
    except NotALeRobotDatasetError as exc:
        problem = str(exc)
        try:
            info = read_info(root) if root.is_dir() else None
        except NotALeRobotDatasetError:
            info = None
        if not isinstance(info, dict) or not isinstance(info.get("features"), dict) or "data_path" not in info:
            info = None
    ctx.info = info
    if info is None:
        return Check("structure", "fail", problem or f"{root} is not a LeRobot dataset")
    try:
        ctx.rows = read_episodes(root).to_pylist()
    except Exception as exc:
        ctx.rows = None
        return Check("structure", "fail", problem or f"meta/episodes is unreadable: {exc}")
    if problem is not None:
        return Check("structure", "fail", problem, {"lerobot_opens": None})

    numbers: dict[str, Any] = {"codebase_version": info.get("codebase_version"),
                               "episodes": info.get("total_episodes"), "frames": info.get("total_frames")}
    problems = []
    # Every episode's video span covers its frames (vt writes one file per episode and camera).
    fps = ctx.fps
    video_keys = [k for k, f in info["features"].items() if isinstance(f, dict) and f.get("dtype") == "video"]
    short = []
    for row in ctx.rows:
        for key in video_keys:
            start, end = row.get(f"videos/{key}/from_timestamp"), row.get(f"videos/{key}/to_timestamp")
            if start is None or end is None or abs((end - start) - row["length"] / fps) > 1.0 / fps:
                short.append(f"episode {row['episode_index']} {key}")
    if short:
        problems.append(f"video spans do not match the episode lengths: {', '.join(short[:3])}"
                        + (f" and {len(short) - 3} more" if len(short) > 3 else ""))
    numbers["videos"] = len(video_keys)

    loaded = "not opened (stock_load=False)"
    if stock_load:
        try:
            loaded = _open_with_lerobot(root, info)
            numbers["lerobot_opens"] = True
        except Exception as exc:
            numbers["lerobot_opens"] = False
            problems.append(f"the stock LeRobotDataset cannot load it ({_explain(exc)})")
    if problems:
        return Check("structure", "fail", "; ".join(problems), numbers)
    detail = (f"LeRobot {info.get('codebase_version')}: {info.get('total_episodes')} episodes, "
              f"{info.get('total_frames')} frames, {len(list((root / 'data').rglob('*.parquet')))} data files "
              f"readable, counts agree, {len(video_keys)} videos per episode; {loaded}")
    return Check("structure", "ok", detail, numbers)


def _explain(exc: BaseException) -> str:
    """'Type: message' of an exception and of its root cause, one line each part, shortened."""

    def line(e: BaseException) -> str:
        lines = [x.strip() for x in str(e).splitlines() if x.strip()]
        text = lines[0] if len(lines) <= 1 else f"{lines[0][:80]} ... {lines[-1]}"
        return f"{type(e).__name__}: {text[:200]}"

    root, seen = exc, {id(exc)}
    while (root.__cause__ or root.__context__) is not None and id(root.__cause__ or root.__context__) not in seen:
        root = root.__cause__ or root.__context__
        seen.add(id(root))
    return line(exc) if root is exc else f"{line(exc)}; caused by {line(root)}"


@contextlib.contextmanager
def _offline_and_quiet():
    """No Hub access (a local dataset that does not load must not start a download) and no lerobot chatter."""
    import huggingface_hub.constants as hf_constants

    saved = hf_constants.HF_HUB_OFFLINE
    loggers = [logging.getLogger(n) for n in ("lerobot.datasets.utils", "lerobot.datasets.dataset_metadata",
                                              "lerobot.datasets.lerobot_dataset", "datasets")]
    levels = [lg.level for lg in loggers]
    hf_constants.HF_HUB_OFFLINE = True
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        hf_constants.HF_HUB_OFFLINE = saved
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _open_with_lerobot(root: Path, info: dict) -> str:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    with _offline_and_quiet():
        ds = LeRobotDataset("vt/validate", root=root, video_backend="pyav")
        n = len(ds)
        if n != int(info["total_frames"]) or ds.num_episodes != int(info["total_episodes"]):
            raise ValueError(f"it sees {n} frames and {ds.num_episodes} episodes, info.json says "
                             f"{info['total_frames']} and {info['total_episodes']}")
        shape = None
        declared = {k: f for k, f in info["features"].items() if isinstance(f, dict) and "shape" in f}
        for i in sorted({0, n - 1}):
            item = ds[i]
            wrong = []
            for key, spec in declared.items():
                if key in item and hasattr(item[key], "dtype"):
                    dtype, want = schema.stock_load(spec)
                    have = (str(item[key].dtype).removeprefix("torch."), tuple(item[key].shape))
                    if have != (dtype, want):
                        wrong.append(f"{key} loads as {have[0]} {have[1]}, info.json implies {dtype} {want}")
            if wrong:
                raise ValueError("; ".join(wrong))
            if schema.RGB in item:
                rgb = item[schema.RGB]
                shape = tuple(rgb.shape)
                lo, hi = float(rgb.min()), float(rgb.max())
                if not (0.0 <= lo and hi <= 1.0):
                    raise ValueError(f"decoded RGB of frame {i} spans [{lo}, {hi}], not [0, 1]")
    return f"LeRobotDataset opens it ({n} frames; frames 0 and {n - 1} decode" + \
        (f", RGB {shape})" if shape else ")")


def _schema(ctx: _Context) -> Check:
    import pyarrow.parquet as pq

    info = ctx.info
    size = ctx.image_size
    if size is None:
        return Check("schema", "fail", f"no {schema.RGB} feature with a shape and no vt.config.image_size: "
                                       f"cannot tell the image size")
    found = info["features"]
    expected = schema.features(size, schema.tactile_size_of(found) if isinstance(found, dict) else None)
    problems, missing, wrong = [], [], []
    for key, spec in expected.items():
        have = found.get(key)
        if not isinstance(have, dict):
            missing.append(key)
            continue
        shape = tuple(have.get("shape") or ())
        if have.get("dtype") != spec["dtype"] or shape != tuple(spec["shape"]):
            wrong.append(f"{key} is {have.get('dtype')} {shape}, expected {spec['dtype']} {tuple(spec['shape'])}")
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        if key not in found:
            missing.append(key)
    if missing:
        problems.append(f"missing from info.json: {', '.join(missing)}")
    if schema.DEPTH in missing and schema.LEGACY_DEPTH in found:
        problems.append(f"depth is the video {schema.LEGACY_DEPTH} of an older vt layout (stock LeRobot policies "
                        f"take it for an RGB camera): rewrite the dataset with `vt label DIR --out NEW_DIR`")
    problems += wrong

    # The data files hold every non-video feature as a column with the right element type.
    arrow_schema, checked_file = None, None
    for path in sorted((ctx.root / "data").rglob("*.parquet")):
        try:
            arrow_schema, checked_file = pq.read_schema(path), path
            break
        except Exception:
            continue
    if arrow_schema is None:
        problems.append("no readable data file to check the columns of")
    else:
        absent, typed = [], []
        for key, spec in expected.items():
            if spec["dtype"] == "video":
                continue
            if key not in arrow_schema.names:
                absent.append(key)
                continue
            leaf = str(_leaf_type(arrow_schema.field(key).type))
            if _ARROW_LEAF.get(spec["dtype"], spec["dtype"]) != leaf:
                typed.append(f"{key} holds {leaf}")
        if absent:
            problems.append(f"no data column {', '.join(absent)} in {checked_file.name}")
        if typed:
            problems.append(f"column types differ from the features: {', '.join(typed)}")

    vt = info.get("vt")
    vt_problems = []
    if not isinstance(vt, dict):
        vt_problems.append("no vt block (meta/vt.json)")
        vt = {}
    for key in ("config", "code_version"):
        if not vt.get(key):
            vt_problems.append(f"vt.{key} missing")
    labels = vt.get("labels") or {}
    for key, fields in (("contact", ("on_force", "off_force", "filter_samples")),
                        ("alignment", ("min_shift", "max_shift", "seed"))):
        params = labels.get(key)
        if not isinstance(params, dict) or not set(fields) <= set(params):
            vt_problems.append(f"vt.labels.{key} missing or incomplete (needs {', '.join(fields)})")
    camera = vt.get("camera") or {}
    for key, shape in (("intrinsics", (3, 3)), ("camera_to_world", (4, 4))):
        try:
            value = np.asarray(camera.get(key), dtype=np.float64)
            good = value.shape == shape and bool(np.all(np.isfinite(value)))
        except (TypeError, ValueError):
            good = False
        if not good:
            vt_problems.append(f"vt.camera.{key} is not a finite {shape[0]}x{shape[1]} matrix")
    problems += vt_problems
    extra = sorted(set(found) - set(expected) - {"timestamp", "frame_index", "episode_index", "index", "task_index"})
    numbers = {"image_size": size, "expected": len(expected), "missing": missing, "wrong": wrong,
               "extra": extra, "vt_problems": vt_problems}
    if problems:
        return Check("schema", "fail", "; ".join(problems), numbers)
    code = vt.get("code_version") or {}
    code_text = code.get("git_commit", "")[:10] if isinstance(code, dict) else str(code)
    return Check("schema", "ok",
                 f"all {len(expected)} vt features with their dtype and shape (images {size} px) in info.json and "
                 f"the data columns{f', {len(extra)} extra' if extra else ''}; vt block: config, code_version "
                 f"{code_text or '?'}, label parameters, camera intrinsics and extrinsics", numbers)


# --- one pass over the data ------------------------------------------------------------
_SMALL = (schema.STATE, schema.ACTION, schema.REWARD, schema.DONE, schema.SUCCESS, schema.CONTACT_NEXT,
          schema.PARTNER, schema.PARTNER_SHIFT, schema.TRUTH_CONTACT_NEXT, schema.TRUTH_PEG_POS,
          schema.TRUTH_OUTCOME, schema.POLICY, "timestamp", "frame_index", "episode_index", "index")


def _scan(ctx: _Context, max_pairs: int, pairs_per_episode: int) -> None:
    """Read every episode once: per-frame small arrays, value problems, the flow tests' raw numbers."""
    import pyarrow as pa

    info, rows = ctx.info, ctx.rows
    size = ctx.image_size
    n_sample = max(1, min(len(rows), math.ceil(max_pairs / pairs_per_episode)))
    sampled = {int(rows[int(i)]["episode_index"]) for i in np.unique(np.linspace(0, len(rows) - 1, n_sample).round())}
    camera = ((info.get("vt") or {}).get("camera") or {})
    try:
        K = np.asarray(camera["intrinsics"], dtype=np.float64).reshape(3, 3)
        world_to_cam = np.linalg.inv(np.asarray(camera["camera_to_world"], dtype=np.float64).reshape(4, 4))
    except (KeyError, TypeError, ValueError, np.linalg.LinAlgError):
        K = world_to_cam = None

    arrays: dict[str, list] = {k: [] for k in _SMALL}
    episode_of = []
    v = ctx.values
    v.update(nonfinite={}, ft_bad=[], length_bad=[], frame_index_bad=[], episode_index_bad=[], mask_bad=[],
             missing_columns=set(), float_columns=set(), max_ts_error=0.0, max_action=0.0)
    f = ctx.flow
    f.update(tip_errors=[], tip_pairs_seen=0, zero_pairs=0, moving_tip_pairs=0, candidates=[], have_flow=True)
    for pos, ep in enumerate(iter_episodes(ctx.root, info, rows)):
        if ep.error is not None:
            ctx.unreadable.append(ep.index)
            continue
        table = ep.table
        n = table.num_rows
        if n != ep.length:
            v["length_bad"].append(f"episode {ep.index}: {n} rows, metadata says {ep.length}")
        if n == 0:
            continue
        for name in table.column_names:
            leaf = _leaf_type(table.schema.field(name).type)
            if pa.types.is_floating(leaf):
                v["float_columns"].add(name)
                if name == schema.FLOW:
                    continue  # checked below, read once
                values = _column(table, name)
                bad = int(np.count_nonzero(~np.isfinite(values)))
                if bad:
                    v["nonfinite"][name] = v["nonfinite"].get(name, 0) + bad
        for key in _SMALL:
            if key not in table.column_names:
                v["missing_columns"].add(key)
                width = {schema.STATE: 13, schema.ACTION: 3, schema.TRUTH_PEG_POS: 3}.get(key, 1)
                arrays[key].append(np.zeros((n, width)))
                continue
            arrays[key].append(_column(table, key).reshape(n, -1))
        episode_of.append(np.full(n, pos))
        if schema.FORCE_TORQUE in table.column_names:
            ft = _column(table, schema.FORCE_TORQUE)
            if ft.size != n * 32 * 6:
                v["ft_bad"].append(f"episode {ep.index}: {ft.size // max(n, 1)} values a frame")
        # Per-frame bookkeeping: frame_index 0..n-1, episode_index constant, timestamps.
        if {"frame_index", "timestamp", "episode_index"} <= set(table.column_names):
            fi = table.column("frame_index").to_numpy()
            if not np.array_equal(fi, np.arange(n)):
                v["frame_index_bad"].append(ep.index)
            if not np.all(table.column("episode_index").to_numpy() == ep.index):
                v["episode_index_bad"].append(ep.index)
            ts = table.column("timestamp").to_numpy().astype(np.float64)
            with np.errstate(invalid="ignore"):
                err = np.abs(ts - fi / ctx.fps)
            if err.size:
                worst = float(np.nanmax(err)) if np.any(np.isfinite(err)) else math.inf
                v["max_ts_error"] = max(v["max_ts_error"], worst)
        if schema.ACTION in table.column_names and n:
            a = np.abs(_column(table, schema.ACTION))
            v["max_action"] = max(v["max_action"], float(np.nanmax(a)) if a.size else 0.0)

        if schema.FLOW not in table.column_names or schema.FLOW_MASK not in table.column_names or size is None:
            f["have_flow"] = False
            continue
        flow = _column(table, schema.FLOW).astype(np.float32, copy=False)
        mask = _column(table, schema.FLOW_MASK)
        if flow.size != n * size * size * 2 or mask.size != n * size * size:
            f["have_flow"] = False
            continue
        bad = int(np.count_nonzero(~np.isfinite(flow)))
        if bad:
            v["nonfinite"][schema.FLOW] = v["nonfinite"].get(schema.FLOW, 0) + bad
            flow = np.where(np.isfinite(flow), flow, 0.0).astype(np.float32)
        flow = flow.reshape(n, size, size, 2)
        mask = mask.reshape(n, size, size)
        if np.any((mask != 0) & (mask != 1)):
            v["mask_bad"].append(ep.index)
        valid = mask == 1
        state = arrays[schema.STATE][-1]
        _flow_episode(ctx, ep, flow, valid, state, K, world_to_cam, sampled, pairs_per_episode)
    ctx.arrays = {k: (np.concatenate(a) if a else np.zeros((0, 1))) for k, a in arrays.items()}
    ctx.episode_of = np.concatenate(episode_of) if episode_of else np.zeros(0, dtype=int)
    if f["candidates"]:
        _photometric(ctx, max_pairs)


def moving_pixels(flow: np.ndarray, valid: np.ndarray, min_flow: float = FLOW_MIN_PX) -> np.ndarray:
    """(H, W) bool: valid, |flow| >= min_flow, and the nearest-neighbour target is another pixel."""
    du, dv = flow[..., 0], flow[..., 1]
    with np.errstate(invalid="ignore"):
        moves = (np.floor(0.5 + du) != 0) | (np.floor(0.5 + dv) != 0)
        return valid & (np.hypot(du, dv) >= min_flow) & moves


def _project(points: np.ndarray, K: np.ndarray, world_to_cam: np.ndarray) -> np.ndarray:
    """(N, 3) world points -> (N, 2) pixel positions (u along columns, v along rows); nan behind the camera."""
    p = points @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
    depth = -p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 2] + K[0, 0] * p[:, 0] / depth
        v = K[1, 2] - K[1, 1] * p[:, 1] / depth
    uv = np.stack([u, v], axis=1)
    uv[depth <= 0] = np.nan
    return uv


def _flow_episode(ctx, ep, flow, valid, state, K, world_to_cam, sampled, pairs_per_episode) -> None:
    f = ctx.flow
    n, size = flow.shape[0], flow.shape[1]
    if n < 2:
        return
    nonzero = np.any(flow != 0, axis=-1)  # (n, H, W)
    tip = state[:, :3].astype(np.float64)
    tip_moved_mm = np.linalg.norm(np.diff(tip, axis=0), axis=1) * 1000.0
    for t in range(n - 1):
        if tip_moved_mm[t] >= ZERO_MIN_TIP_MM:
            f["moving_tip_pairs"] += 1
            f["zero_pairs"] += not nonzero[t].any()
    if K is not None:
        uv = _project(tip, K, world_to_cam)
        radius = max(3.0, 3.0 * size / 64)
        for t in range(n - 1):
            d = uv[t + 1] - uv[t]
            if not np.all(np.isfinite(d)) or np.hypot(*d) < TIP_MIN_MOTION_PX:
                continue
            f["tip_pairs_seen"] += 1
            u0, v0 = uv[t]
            c0, c1 = int(max(0, math.floor(u0 - radius))), int(min(size, math.ceil(u0 + radius) + 1))
            r0, r1 = int(max(0, math.floor(v0 - radius))), int(min(size, math.ceil(v0 + radius) + 1))
            if c0 >= c1 or r0 >= r1:
                continue
            rr, cc = np.mgrid[r0:r1, c0:c1]
            near = np.hypot(cc + 0.5 - u0, rr + 0.5 - v0) <= radius
            sel = near & nonzero[t, r0:r1, c0:c1] & valid[t, r0:r1, c0:c1]
            if sel.sum() < TIP_MIN_PIXELS:
                continue  # the tip is hidden (in the hole, behind the arm) or out of view
            seen = np.median(flow[t, r0:r1, c0:c1][sel], axis=0)
            f["tip_errors"].append(float(np.hypot(*(seen - d)) / np.hypot(*d)))
    if ep.index in sampled:
        counts = np.array([moving_pixels(flow[t], valid[t]).sum() for t in range(n - 1)])
        good = np.flatnonzero(counts >= FLOW_MIN_MOVING)
        if good.size:
            pick = good[np.unique(np.linspace(0, good.size - 1, min(pairs_per_episode, good.size)).round().astype(int))]
            for t in pick:
                f["candidates"].append((ep, int(t), flow[t].copy(), valid[t].copy()))


def flow_photometric_ratio(rgb0: np.ndarray, rgb1: np.ndarray, flow: np.ndarray, valid: np.ndarray,
                           min_flow: float = FLOW_MIN_PX) -> tuple[float, int, float, float]:
    """(ratio, moving pixels, error with the flow, error with zero flow) for one pair of frames.

    On the moving pixels (see moving_pixels), labels.photometric_error of the luma of the (H, W, 3)
    images with the flow, divided by the same with zero flow. A ratio well below 1 means the flow
    explains the next frame; nan when no pixel moves or zero flow already explains it perfectly.
    """
    from vtdata.labels import photometric_error

    moving = moving_pixels(flow, valid, min_flow)
    count = int(moving.sum())
    if count == 0:
        return float("nan"), 0, float("nan"), float("nan")
    y0 = np.asarray(rgb0, dtype=np.float64) @ LUMA if np.ndim(rgb0) == 3 else np.asarray(rgb0, np.float64)
    y1 = np.asarray(rgb1, dtype=np.float64) @ LUMA if np.ndim(rgb1) == 3 else np.asarray(rgb1, np.float64)
    with_flow = photometric_error(y0, y1, flow, moving)
    zero = photometric_error(y0, y1, np.zeros_like(flow), moving)
    ratio = with_flow / zero if zero > 0 else float("nan")
    return float(ratio), count, float(with_flow), float(zero)


def decode_rgb(root: Path, info: dict, row: dict, frames: int | None = None) -> np.ndarray:
    """(T, H, W, 3) uint8: the frames of an episode's RGB video span (the first `frames` only), via PyAV."""
    import av

    rel = info["video_path"].format(video_key=schema.RGB, chunk_index=row[f"videos/{schema.RGB}/chunk_index"],
                                    file_index=row[f"videos/{schema.RGB}/file_index"])
    start = float(row.get(f"videos/{schema.RGB}/from_timestamp") or 0.0)
    fps = float(info.get("fps") or schema.FPS)
    wanted = int(row["length"]) if frames is None else min(int(frames), int(row["length"]))
    out = []
    with av.open(str(Path(root) / rel)) as container:
        stream = container.streams.video[0]
        for frame in container.decode(stream):
            ts = float(frame.pts * stream.time_base) if frame.pts is not None else len(out) / fps
            if ts < start - 0.5 / fps:
                continue
            out.append(frame.to_ndarray(format="rgb24"))
            if len(out) >= wanted:
                break
    return np.stack(out) if out else np.zeros((0, 0, 0, 3), np.uint8)


def _photometric(ctx: _Context, max_pairs: int) -> None:
    f = ctx.flow
    results, decode_errors = [], []
    by_episode: dict[int, list] = {}
    for cand in f["candidates"][:max_pairs]:
        by_episode.setdefault(cand[0].index, []).append(cand)
    for _, cands in by_episode.items():
        ep = cands[0][0]
        try:
            rgb = decode_rgb(ctx.root, ctx.info, ep.row, frames=max(c[1] for c in cands) + 2)
        except Exception as exc:
            decode_errors.append(f"episode {ep.index}: {type(exc).__name__}: {exc}")
            continue
        for _, t, flow, valid in cands:
            if t + 1 >= len(rgb) or rgb.shape[1:3] != flow.shape[:2]:
                decode_errors.append(f"episode {ep.index}: {len(rgb)} decoded frames of shape {rgb.shape[1:3]}")
                break
            ratio, count, e_flow, e_zero = flow_photometric_ratio(rgb[t], rgb[t + 1], flow, valid)
            if math.isfinite(ratio):
                results.append((ep.index, t, ratio, count, e_flow, e_zero))
    f["photometric"] = results
    f["decode_errors"] = decode_errors


def _unreadable_note(ctx) -> str:
    if not ctx.unreadable:
        return ""
    return f"; {len(ctx.unreadable)} episode(s) unreadable and skipped: {ctx.unreadable[:5]} (see structure)"


def _values(ctx: _Context) -> Check:
    from vtdata.cell.env import CellConfig

    v, info = ctx.values, ctx.info
    bound = float(CellConfig().max_displacement)
    problems = []
    if v["missing_columns"]:
        problems.append(f"data columns missing: {', '.join(sorted(v['missing_columns']))}")
    if v["nonfinite"]:
        problems.append("NaN/inf in " + ", ".join(f"{k} ({n})" for k, n in sorted(v["nonfinite"].items())))
    if v["max_action"] > bound * (1 + 1e-5):
        problems.append(f"max |action| {v['max_action']:.4g} m exceeds the cell's bound {bound} m")
    ft_spec = info["features"].get(schema.FORCE_TORQUE)
    ft_shape = tuple(ft_spec.get("shape") or ()) if isinstance(ft_spec, dict) else (32, 6)  # absent: see schema
    if ft_shape != (32, 6):
        problems.append(f"{schema.FORCE_TORQUE} has shape {ft_shape} in info.json, expected (32, 6)")
    if v["ft_bad"]:
        problems.append(f"F/T windows of the wrong size: {', '.join(v['ft_bad'][:3])}")
    if v["max_ts_error"] > TIMESTAMP_TOL_S:
        problems.append(f"timestamps differ from frame_index / {ctx.fps:g} by up to {v['max_ts_error']:.3g} s")
    if v["length_bad"]:
        problems.append("; ".join(v["length_bad"][:3]))
    if v["frame_index_bad"]:
        problems.append(f"frame_index is not 0..length-1 in episodes {v['frame_index_bad'][:5]}")
    if v["episode_index_bad"]:
        problems.append(f"episode_index column disagrees with meta/episodes in episodes {v['episode_index_bad'][:5]}")
    if v["mask_bad"]:
        problems.append(f"{schema.FLOW_MASK} holds values other than 0/1 in episodes {v['mask_bad'][:5]}")
    episode_ids = [int(r["episode_index"]) for r in ctx.rows]
    if episode_ids != list(range(len(episode_ids))):
        problems.append(f"episode indices are not contiguous 0..{len(episode_ids) - 1}: {episode_ids[:8]}")
    index = ctx.arrays["index"].reshape(-1)
    expected_index = np.concatenate([np.arange(int(r["dataset_from_index"]), int(r["dataset_to_index"]))
                                     for r in ctx.rows if int(r["episode_index"]) not in ctx.unreadable] or
                                    [np.zeros(0, int)])
    if index.shape != expected_index.shape or not np.array_equal(index, expected_index):
        problems.append("global index column does not match meta/episodes' dataset_from/to_index")
    elif not ctx.unreadable and not np.array_equal(index, np.arange(index.size)):
        problems.append(f"global index is not contiguous 0..{index.size - 1}")
    numbers = {"frames": int(index.size), "float_columns": len(v["float_columns"]), "nonfinite": v["nonfinite"],
               "max_abs_action_m": v["max_action"], "action_bound_m": bound, "ft_shape": list(ft_shape),
               "max_timestamp_error_s": v["max_ts_error"], "unreadable_episodes": ctx.unreadable}
    note = _unreadable_note(ctx)
    if problems:
        return Check("values", "fail", "; ".join(problems) + note, numbers)
    detail = (f"{index.size} frames: no NaN/inf in {len(v['float_columns'])} float columns; max |action| "
              f"{v['max_action']:.4f} m <= {bound} m; F/T windows {ft_shape}; max |timestamp - frame_index/"
              f"{ctx.fps:g}| {v['max_ts_error']:.1e} s; episodes 0..{len(episode_ids) - 1}, frame and global "
              f"indices contiguous")
    return Check("values", "warn" if note else "ok", detail + note, numbers)


def _flow(ctx: _Context) -> Check:
    f = ctx.flow
    if not f["have_flow"]:
        return Check("flow", "fail", f"{schema.FLOW} / {schema.FLOW_MASK} missing or of the wrong size in the "
                                     f"data files")
    parts, texts, numbers = {}, [], {}
    # photometric
    results = f.get("photometric", [])
    ratios = np.array([r[2] for r in results])
    numbers.update(photometric_pairs=len(results), photometric_candidates=len(f["candidates"]),
                   photometric_moving_pixels=int(sum(r[3] for r in results)),
                   photometric_ratios=[round(float(x), 3) for x in ratios])
    if len(results) >= FLOW_MIN_PAIRS:
        median = float(np.median(ratios))
        numbers["photometric_median_ratio"] = median
        parts["photometric"] = "fail" if median > FLOW_MAX_RATIO else "ok"
        texts.append(f"photometric: median error ratio flow/zero-flow {median:.2f} "
                     f"({'> ' if median > FLOW_MAX_RATIO else '<= '}{FLOW_MAX_RATIO}) over {len(results)} pairs, "
                     f"{numbers['photometric_moving_pixels']} moving px")
    else:
        numbers["photometric_median_ratio"] = float(np.median(ratios)) if len(results) else None
        parts["photometric"] = "warn"
        texts.append(f"photometric: not judged, only {len(results)} sampled pair(s) with >= {FLOW_MIN_MOVING} pixels "
                     f"moving >= {FLOW_MIN_PX:g} px (need {FLOW_MIN_PAIRS}; at {ctx.image_size} px the motion is "
                     f"mostly sub-pixel)")
    if f.get("decode_errors"):
        parts["decode"] = "fail"
        texts.append(f"RGB decoding: {f['decode_errors'][0]}")
    # tip
    errors = np.array(f["tip_errors"])
    numbers.update(tip_pairs=int(errors.size), tip_pairs_with_motion=f["tip_pairs_seen"])
    if errors.size >= TIP_MIN_PAIRS:
        median = float(np.median(errors))
        numbers["tip_median_error"] = median
        parts["tip"] = "fail" if median > TIP_MAX_ERROR else "ok"
        texts.append(f"tip: flow near the peg tip vs its projected motion, median error {median:.0%} "
                     f"({'>' if median > TIP_MAX_ERROR else '<='} {TIP_MAX_ERROR:.0%}) over {errors.size} pairs")
    else:
        numbers["tip_median_error"] = float(np.median(errors)) if errors.size else None
        parts["tip"] = "warn"
        texts.append(f"tip: not judged, the tip is visible with flow in {errors.size} of "
                     f"{f['tip_pairs_seen']} moving pairs (need {TIP_MIN_PAIRS})")
    # zero
    moving, zero = f["moving_tip_pairs"], f["zero_pairs"]
    numbers.update(zero_flow_pairs=zero, moving_tip_pairs=moving)
    share = zero / moving if moving else 0.0
    parts["zero"] = "fail" if moving >= 3 and share > ZERO_MAX_SHARE else "ok"
    texts.append(f"zero: flow all zero in {zero} of {moving} pairs where the tip moved >= {ZERO_MIN_TIP_MM:g} mm")
    numbers["parts"] = parts
    note = _unreadable_note(ctx)
    status = _worst(list(parts.values()) + (["warn"] if note else []))
    return Check("flow", status, "; ".join(texts) + note, numbers)


def _contact(ctx: _Context) -> Check:
    from vtdata.labels import agreement

    label = ctx.arrays[schema.CONTACT_NEXT].reshape(-1).astype(bool)
    truth = ctx.arrays[schema.TRUTH_CONTACT_NEXT].reshape(-1).astype(bool)
    a = agreement(label, truth)
    numbers = {k: a[k] for k in ("accuracy", "precision", "recall", "f1", "tp", "fp", "fn", "tn", "n")}
    numbers.update(label_positive=int(label.sum()), truth_positive=int(truth.sum()))
    detail = (f"{schema.CONTACT_NEXT} vs {schema.TRUTH_CONTACT_NEXT} over {a['n']} frames: accuracy "
              f"{a['accuracy']:.3f}, F1 {a['f1']:.3f} (tp {a['tp']}, fp {a['fp']}, fn {a['fn']}, tn {a['tn']}; "
              f"contact in {int(truth.sum())} truth / {int(label.sum())} label frames)")
    note = _unreadable_note(ctx)
    if a["n"] == 0:
        return Check("contact", "warn", "no frames to compare" + note, numbers)
    if a["accuracy"] < CONTACT_MIN_ACCURACY:
        return Check("contact", "fail", detail + f"; accuracy below {CONTACT_MIN_ACCURACY}" + note, numbers)
    if not truth.any():
        return Check("contact", "warn", detail + "; no contact at all in the truth, the agreement says little"
                     + note, numbers)
    return Check("contact", "warn" if note else "ok", detail + note, numbers)


def _pairs(ctx: _Context) -> Check:
    params, recorded = ctx.alignment()
    lo, hi = int(params["min_shift"]), int(params["max_shift"])
    partner = ctx.arrays[schema.PARTNER].reshape(-1).astype(np.int64)
    shift = ctx.arrays[schema.PARTNER_SHIFT].reshape(-1).astype(np.int64)
    index = ctx.arrays["index"].reshape(-1).astype(np.int64)
    frame = ctx.arrays["frame_index"].reshape(-1).astype(np.int64)
    pos = ctx.episode_of
    starts = np.array([int(r["dataset_from_index"]) for r in ctx.rows], dtype=np.int64)
    ends = np.array([int(r["dataset_to_index"]) for r in ctx.rows], dtype=np.int64)
    lengths = np.array([int(r["length"]) for r in ctx.rows], dtype=np.int64)
    n = partner.size
    has = partner >= 0
    problems = []
    outside = has & ((partner < starts[pos]) | (partner >= ends[pos]))
    mismatch = has & (partner != index + shift)
    min_mm = float(params.get("min_distance_mm") or 0.0)
    too_close = np.zeros_like(has)
    if min_mm > 0:
        # The min-distance rule (AlignmentParams) may reach past max_shift for a far-enough partner, and may
        # leave a frame without one; what it guarantees is the distance.
        bad_shift = has & (np.abs(shift) < lo)
        tips = ctx.arrays[schema.STATE].reshape(n, -1)[:, :3].astype(np.float64)
        safe = np.where(has, partner, 0)
        too_close = has & (np.linalg.norm(tips[safe] - tips, axis=1) < min_mm / 1000.0 - 1e-6)
        if too_close.any():
            problems.append(f"{int(too_close.sum())} partners closer than min_distance_mm {min_mm:g}")
    else:
        bad_shift = has & ((np.abs(shift) < lo) | (np.abs(shift) > hi))
    bad_none = (partner < -1) | (~has & (shift != 0))
    if outside.any():
        problems.append(f"{int(outside.sum())} partners outside their frame's episode")
    if mismatch.any():
        problems.append(f"{int(mismatch.sum())} partners != index + shift")
    if bad_shift.any():
        problems.append(f"{int(bad_shift.sum())} |shift| outside {lo}..{hi}")
    if bad_none.any():
        problems.append(f"{int(bad_none.sum())} frames with an invalid 'no partner' entry")
    # A frame may lack a partner only when no frame of its episode is >= min_shift away.
    room = np.maximum(frame, lengths[pos] - 1 - frame)
    unexplained = ~has & (room >= lo) & (min_mm <= 0)
    share = float(has.mean()) if n else 0.0
    numbers = {"frames": int(n), "with_partner": int(has.sum()), "share": share, "min_shift": lo, "max_shift": hi,
               "params_recorded": recorded, "outside_episode": int(outside.sum()),
               "index_mismatch": int(mismatch.sum()),
               "shift_out_of_range": int(bad_shift.sum()), "missing_without_reason": int(unexplained.sum()),
               "min_distance_mm": min_mm, "closer_than_min_distance": int(too_close.sum()),
               "aligned": int(has.sum()), "misaligned": int(has.sum())}
    status = "ok"
    if share < PAIRS_MIN_SHARE:
        if unexplained.any():
            problems.append(f"only {share:.0%} of the frames have a partner (< {PAIRS_MIN_SHARE:.0%}), "
                            f"{int(unexplained.sum())} of them in episodes long enough for one")
        else:
            status = "warn"
    shifts = np.abs(shift[has])
    span = f"{int(shifts.min())}..{int(shifts.max())}" if shifts.size else "-"
    recorded_text = f"recorded {lo}..{hi}" + (f", min distance {min_mm:g} mm" if min_mm > 0 else "") + \
        ("" if recorded else ", defaults: not in info.json")
    head = f"{int(has.sum())}/{n} frames ({share:.0%}) have a misaligned partner (expected >= {PAIRS_MIN_SHARE:.0%})"
    note = _unreadable_note(ctx)
    if problems:
        example = ""
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            example = (f" (e.g. frame {int(index[i])} -> {int(partner[i])}, its episode spans "
                       f"{int(starts[pos[i]])}..{int(ends[pos[i]]) - 1})")
        detail = "; ".join(problems) + example + f"; {head}; |shift| {span} ({recorded_text})"
        return Check("pairs", "fail", detail + note, numbers)
    detail = (f"{head}; all in their own episode at index + shift; |shift| {span} ({recorded_text}); "
              f"aligned/misaligned samples {int(has.sum())}/{int(has.sum())} = 50/50")
    if status == "warn":
        detail += "; the frames without one are in episodes too short to have one"
    if not recorded:
        status = _worst([status, "warn"])
    return Check("pairs", _worst([status] + (["warn"] if note else [])), detail + note, numbers)
