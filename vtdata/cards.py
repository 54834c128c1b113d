"""The dataset card (README.md on the Hub), rendered from the dataset's own metadata.

``render_dataset_card(dataset_dir)`` reads meta/info.json (and meta/stats.json, meta/tasks.parquet when
present) and fills the jinja2 template ``cards/dataset_card.md`` at the repository root. It never
contacts the Hub (no ``RepoCard.validate()``: in huggingface_hub 1.33 that posts to huggingface.co
whatever HF_ENDPOINT says).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from .schema import DEPTH, LEGACY_DEPTH, RGB
from .store import read_info

CARDS_DIR = Path(__file__).resolve().parents[1] / "cards"
DATASET_TEMPLATE = "dataset_card.md"
DEFAULT_LICENSE = "mit"
DEFAULT_TAGS = ("LeRobot", "vt", "vision-and-touch")
AUTOMATIC_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
MAX_TASKS = 20

LICENSE_TEXT = {
    "mit": "Released under the MIT license.",
    "apache-2.0": "Released under the Apache License 2.0.",
    "cc-by-4.0": "Released under the Creative Commons Attribution 4.0 International license (CC BY 4.0).",
    "cc0-1.0": "Released into the public domain under CC0 1.0.",
}


def _environment():
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(CARDS_DIR)),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )


def card_identity(extra: dict, default_tags, default_name: str) -> tuple[list[str], Any, Any, Any, str]:
    """(tags, repo_id, version, ref, name) of a card from the caller's `extra` (shared by every card kind)."""
    tags = list(default_tags)
    for tag in extra.get("tags") or []:
        if tag not in tags:
            tags.append(str(tag))
    repo_id = extra.get("repo_id")
    version = extra.get("version")
    ref = extra.get("ref") or (f"hf:{repo_id}@{version}" if repo_id and version else None)
    name = extra.get("name") or (repo_id.split("/")[-1] if repo_id else default_name)
    return tags, repo_id, version, ref, name


def _cell(value: Any) -> str:
    """Text for one Markdown table cell."""
    text = "" if value is None else str(value)
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ").strip()


def _description(feature: dict[str, Any]) -> str:
    info = feature.get("info")
    if isinstance(info, dict):
        for key in ("description", "desc", "doc"):
            if isinstance(info.get(key), str):
                return info[key]
        extra = {k: v for k, v in info.items() if not str(k).startswith("video.")}
        if extra:
            return ", ".join(f"{k}: {v}" for k, v in extra.items())
    elif isinstance(info, str):
        return info
    if isinstance(feature.get("description"), str):
        return feature["description"]
    return ""


def _names(names: Any) -> str:
    if names is None:
        return ""
    if isinstance(names, dict):  # older LeRobot style: {"axes": [...]} / {"motors": [...]}
        return "; ".join(f"{k}: {', '.join(map(str, v)) if isinstance(v, list) else v}" for k, v in names.items())
    if isinstance(names, list):
        flat = [str(n) for n in names]
        return ", ".join(flat if len(flat) <= 12 else flat[:12] + [f"... ({len(flat)} names)"])
    return str(names)


def _shape_text(shape: Any) -> str:
    if not isinstance(shape, (list, tuple)):
        return str(shape)
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def _stock_load_text(feature: dict[str, Any]) -> str:
    """What stock LeRobotDataset returns for the feature: dtype and shape of the tensor in an item."""
    from .schema import stock_load

    try:
        dtype, shape = stock_load(feature)
    except (KeyError, TypeError, IndexError, ValueError):
        return ""
    return f"{dtype} {_shape_text(shape)}" + (" in [0, 1]" if feature.get("dtype") in ("video", "image") else "")


def schema_rows(info: dict[str, Any]) -> list[dict[str, str]]:
    rows = []
    for key, feature in (info.get("features") or {}).items():
        if not isinstance(feature, dict):
            continue
        rows.append({
            "key": _cell(key),
            "dtype": _cell(feature.get("dtype")),
            "shape": _cell(_shape_text(feature.get("shape"))),
            "loads": _cell(_stock_load_text(feature)),
            "names": _cell(_names(feature.get("names"))),
            "description": _cell(_description(feature)),
        })
    return rows


def _number(value: Any) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    if isinstance(value, int) or (isinstance(value, float) and value.is_integer() and abs(value) < 1e15):
        return str(int(value))
    if not math.isfinite(value):
        return str(value)
    return f"{value:.4g}"


def _flatten(value: Any) -> list[Any]:
    if isinstance(value, (list, tuple)):
        out: list[Any] = []
        for item in value:
            out.extend(_flatten(item))
        return out
    return [value]


def _summary(value: Any) -> str:
    values = _flatten(value)
    if not values:
        return ""
    if len(values) == 1:
        return _number(values[0])
    if len(values) <= 6:
        return "[" + ", ".join(_number(v) for v in values) + "]"
    numeric = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if len(numeric) == len(values):
        return f"{len(values)} values in [{_number(min(numeric))}, {_number(max(numeric))}]"
    return f"{len(values)} values"


def stats_rows(stats: dict[str, Any], skip: tuple[str, ...] = AUTOMATIC_FEATURES) -> list[dict[str, str]]:
    rows = []
    for key, entry in stats.items():
        if key in skip or not isinstance(entry, dict):
            continue
        count = _flatten(entry.get("count"))
        rows.append({
            "key": _cell(key),
            "count": _cell(_number(count[0]) if count and count[0] is not None else ""),
            **{stat: _cell(_summary(entry.get(stat))) if stat in entry else "" for stat in ("mean", "std", "min", "max")},
        })
    return rows


def _yaml_block(value: Any) -> str:
    import yaml

    return yaml.safe_dump(value, sort_keys=False, allow_unicode=True, default_flow_style=False, width=100).rstrip()


def label_sections(vt: Any) -> list[dict[str, str]]:
    """Readable sub-sections for vt's provenance block (meta/vt.json; info.json's "vt" key in older
    datasets): one per top-level key."""
    if vt is None:
        return []
    if not isinstance(vt, dict):
        return [{"title": "vt", "yaml": _yaml_block(vt), "text": ""}]
    sections = []
    for key, value in vt.items():
        title = str(key).replace("_", " ").strip().capitalize() or str(key)
        if isinstance(value, (dict, list)):
            sections.append({"title": title, "yaml": _yaml_block(value), "text": ""})
        else:
            text = "" if value is None else str(value)
            sections.append({"title": title, "yaml": "", "text": f"`{text}`" if "\n" not in text else text})
    return sections


def _tasks(dataset_dir: Path) -> list[str]:
    path = dataset_dir / "meta" / "tasks.parquet"
    if not path.is_file():
        return []
    try:
        import pyarrow.parquet as pq

        table = pq.read_table(path)
        column = "task" if "task" in table.column_names else ("__index_level_0__" if "__index_level_0__" in table.column_names else None)
        return [str(t) for t in table[column].to_pylist()] if column else []
    except Exception:  # the card must not fail on an odd tasks file
        return []


def render_dataset_card(dataset_dir: str | os.PathLike, extra: dict[str, Any] | None = None) -> str:
    """Render the README.md dataset card of a LeRobot dataset directory.

    ``extra`` may set: ``license`` (an SPDX-like id, default "mit" or info["vt"]["license"]), ``title``,
    ``description``, ``pretty_name``, ``tags`` (added to LeRobot, vt, vision-and-touch), ``repo_id``,
    ``version``, ``ref`` and ``license_text``.
    """
    dataset_dir = Path(dataset_dir)
    extra = dict(extra or {})
    info = read_info(dataset_dir)
    stats_path = dataset_dir / "meta" / "stats.json"
    stats = json.loads(stats_path.read_text(encoding="utf-8")) if stats_path.is_file() else {}
    vt = info.get("vt")

    license_id = str(extra.get("license") or (vt.get("license") if isinstance(vt, dict) else None) or DEFAULT_LICENSE)
    tags, repo_id, version, ref, name = card_identity(extra, DEFAULT_TAGS, dataset_dir.name)
    tasks = _tasks(dataset_dir)

    context = {
        "license": license_id,
        "license_text": extra.get("license_text") or LICENSE_TEXT.get(
            license_id, f"Released under the license `{license_id}` (see the front matter)."),
        "tags": tags,
        "pretty_name": extra.get("pretty_name"),
        "title": extra.get("title") or f"{name}: a vision-and-touch peg-insertion dataset",
        "description": extra.get("description") or (
            "Simulated contact-rich peg insertion in a MuJoCo KUKA iiwa cell, in the LeRobot v3.0 format, "
            "for learning multimodal (vision and touch) representations as in Lee et al. (ICRA 2019). "
            "The schema below lists what each frame records."),
        "ref": ref,
        "repo_id": repo_id,
        "info": {
            "codebase_version": info.get("codebase_version"),
            "robot_type": info.get("robot_type"),
            "fps": info.get("fps"),
            "total_episodes": info.get("total_episodes"),
            "total_frames": info.get("total_frames"),
            "total_tasks": info.get("total_tasks", len(tasks)),
            "video_path": info.get("video_path"),
        },
        "tasks": tasks[:MAX_TASKS],
        "more_tasks": max(0, len(tasks) - MAX_TASKS),
        "schema": schema_rows(info),
        # the current vt layout (depth an array, not a camera): the card explains stock training with it
        "vt_layout": DEPTH in (info.get("features") or {}) and LEGACY_DEPTH not in (info.get("features") or {}),
        "camera": RGB, "depth_key": DEPTH,
        "labels": label_sections(vt),
        "stats": stats_rows(stats) if isinstance(stats, dict) else [],
    }
    return _environment().get_template(DATASET_TEMPLATE).render(**context)
