"""The model card (README.md of a trained model), rendered from its checkpoint.json (and eval.json).

``render_model_card(directory)`` reads ``checkpoint.json`` (and ``eval.json`` when present) of a model
directory written by ``vtmodels.train`` and fills the jinja2 template ``cards/model_card.md`` at the
repository root, in the style of the dataset card (:mod:`vtdata.cards`, whose helpers it reuses). It
needs no other file, never imports torch and never contacts the Hub.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from .cards import DEFAULT_LICENSE, LICENSE_TEXT, _cell, card_identity, _environment, _number, _summary, _yaml_block
from .model_store import CARD_FILE, CHECKPOINT_FILE, EVAL_FILE, WEIGHTS_FILE, read_checkpoint, read_eval
from .store import parse_ref

MODEL_TEMPLATE = "model_card.md"
MODEL_TAGS = ("robotics", "vision-and-touch", "self-supervised", "lerobot")
MAX_EVAL_ROWS = 60
MAX_LISTED_EPISODES = 24

_VISION = ("rgb", "depth")
_HAPTIC = ("ft", "proprio")
_FUSION_TEXT = {
    "poe": "Product of Experts: each modality's Gaussian expert and an N(0, I) prior, precision-weighted; "
           "z is the combined mean at inference",
    "concat": "deterministic: the modality codes concatenated, then an MLP to z",
}
# name, description, sha256 known? (files a training run writes; listed when present or recorded)
_KNOWN_FILES = (
    (CHECKPOINT_FILE, "configs, normalization, dataset id, split, latest metrics, sha256 of the binary files"),
    (WEIGHTS_FILE, "the model weights (all encoders and heads)"),
    ("optimizer.pt", "Adam state and RNG states (to resume training exactly)"),
    ("metrics.jsonl", "one JSON line of metrics per epoch"),
    ("loss_curves.png", "train / validation loss curves"),
    ("flow_examples.png", "predicted vs. target optical flow on validation samples"),
    (EVAL_FILE, "evaluation figures"),
    (CARD_FILE, "this model card"),
)


def _modality_text(name: str, config: dict[str, Any]) -> str:
    size = config.get("image_size")
    if name == "rgb":
        return f"RGB camera image, 3 x {size} x {size}, values in [0, 1]"
    if name == "depth":
        return f"depth image, 1 x {size} x {size}, metres"
    if name == "ft":
        return "force/torque: the last 32 samples of the 6-axis wrench (normalized)"
    if name == "proprio":
        return f"proprioception, {config.get('proprio_dim', 13)}-d (normalized)"
    return name


def _objectives(config: dict[str, Any]) -> list[dict[str, str]]:
    modalities = list(config.get("modalities") or [])
    has_flow = "rgb" in modalities
    has_alignment = any(m in modalities for m in _VISION) and any(m in modalities for m in _HAPTIC)
    rows = []

    def add(name: str, *keys: str) -> None:
        weights = [_number(config[k]) for k in keys if k in config]
        rows.append({"name": name, "weight": _cell(" + ".join(weights) if weights else "")})

    if has_flow:
        add("optical flow (endpoint error over valid pixels)", "flow_weight")
        add("flow mask (BCE)", "flow_mask_weight")
    add("contact in the next step (BCE)", "contact_weight")
    if has_alignment:
        add("alignment of haptics and vision (BCE: aligned + misaligned)", "align_weight", "misalign_weight")
    add("next end-effector position (MSE)", "ee_weight")
    if float(config.get("touch_weight") or 0) > 0:
        add("hindsight touch point relative to the tip (MSE, 5 cm units; vt's addition)", "touch_weight")
    if config.get("fusion") == "poe":
        add("KL to the N(0, I) prior", "kl_weight")
    return rows


def _episodes_text(episodes: list[Any]) -> str:
    """Compact episode listing: runs as ranges, long listings cut."""
    try:
        ids = sorted(int(e) for e in episodes)
    except (TypeError, ValueError):
        return ""
    runs: list[str] = []
    start = prev = None
    for e in ids + [None]:
        if start is None:
            start = prev = e
            continue
        if e is not None and e == prev + 1:
            prev = e
            continue
        runs.append(str(start) if start == prev else f"{start}-{prev}")
        start = prev = e
    if len(runs) > MAX_LISTED_EPISODES:
        runs = runs[:MAX_LISTED_EPISODES] + ["..."]
    return "episodes " + ", ".join(runs) if runs else ""


def _split_rows(split: dict[str, Any]) -> tuple[list[dict[str, Any]], str]:
    rows, params = [], []
    order = [k for k in ("train", "val", "test") if k in split] + sorted(
        k for k in split if k not in ("train", "val", "test"))
    names = {"train": "train", "val": "validation", "test": "test"}
    for key in order:
        value = split[key]
        if isinstance(value, (list, tuple)):
            rows.append({"name": names.get(key, key), "count": len(value), "episodes": _episodes_text(list(value))})
        else:
            params.append(f"{key} {_number(value)}")
    return rows, ", ".join(params)


def _code_version(value: Any) -> str:
    if isinstance(value, dict):
        parts = [f"vt {value.get('package') or 'unknown'}"]
        commit = value.get("git_commit")
        if commit:
            parts.append(f"git `{commit}`" + (" (with uncommitted changes)" if value.get("git_dirty") else ""))
        else:
            parts.append("no git commit recorded")
        return ", ".join(parts)
    return f"`{value}`" if value else "not recorded"


def _metric_rows(metrics: Any) -> list[dict[str, str]]:
    if not isinstance(metrics, dict):
        return []
    keys = (["epoch"] if "epoch" in metrics else []) + [k for k in metrics if k != "epoch"]
    return [{"key": _cell(k), "value": _cell(_summary(metrics[k]) if isinstance(metrics[k], (list, tuple))
                                             else _number(metrics[k]))} for k in keys]


def _flatten_figures(value: Any, prefix: str = "") -> list[tuple[str, Any]]:
    if isinstance(value, dict):
        out: list[tuple[str, Any]] = []
        for key, item in value.items():
            out.extend(_flatten_figures(item, f"{prefix}.{key}" if prefix else str(key)))
        return out
    return [(prefix or "value", value)]


def _evaluation(data: Any) -> dict[str, Any] | None:
    if data is None:
        return None
    if not isinstance(data, dict):
        return {"rows": [], "more": 0, "yaml": _yaml_block(data)}
    figures = _flatten_figures(data)
    rows = []
    for key, value in figures[:MAX_EVAL_ROWS]:
        if isinstance(value, (list, tuple)):
            text = _summary(value) if value and not any(isinstance(v, dict) for v in value) else f"{len(value)} entries"
        elif value is None:
            text = ""
        else:
            text = _number(value)
        rows.append({"key": _cell(key), "value": _cell(text)})
    return {"rows": rows, "more": max(0, len(figures) - MAX_EVAL_ROWS), "yaml": ""}


def _file_rows(directory: Path, recorded: dict[str, Any]) -> list[dict[str, str]]:
    rows = []
    known = {name for name, _ in _KNOWN_FILES}
    for name, text in _KNOWN_FILES:
        if name in recorded or name in (CHECKPOINT_FILE, WEIGHTS_FILE, CARD_FILE) or (directory / name).is_file():
            sha = recorded.get(name)
            rows.append({"name": name, "text": text, "sha": f"`{sha}`" if isinstance(sha, str) else ""})
    for name in sorted(recorded):
        if name not in known:
            rows.append({"name": _cell(name), "text": "", "sha": f"`{recorded[name]}`"})
    return rows


def _hub_dataset(reference: Any) -> str | None:
    if not isinstance(reference, str) or not reference.startswith("hf:"):
        return None
    try:
        return parse_ref(reference).repo_id
    except ValueError:
        return None


def render_model_card(directory: str | os.PathLike, extra: dict[str, Any] | None = None) -> str:
    """Render the README.md model card of a trained model directory (needs only checkpoint.json).

    ``eval.json`` adds an evaluation table when present. ``extra`` may set: ``license`` (default "mit"),
    ``license_text``, ``title``, ``description``, ``tags`` (added to robotics, vision-and-touch,
    self-supervised, lerobot), ``repo_id``, ``version``, ``ref`` (the model's own reference) and ``name``.
    Raises NotAModelError (a ValueError) when checkpoint.json is missing or unreadable.
    """
    directory = Path(directory)
    extra = dict(extra or {})
    meta = read_checkpoint(directory)
    config = meta.get("model_config") if isinstance(meta.get("model_config"), dict) else {}
    train_config = meta.get("train_config") if isinstance(meta.get("train_config"), dict) else {}
    dataset = meta.get("dataset") if isinstance(meta.get("dataset"), dict) else {}
    split = meta.get("split") if isinstance(meta.get("split"), dict) else {}
    recorded = meta.get("files") if isinstance(meta.get("files"), dict) else {}

    license_id = str(extra.get("license") or DEFAULT_LICENSE)
    tags, repo_id, version, ref, name = card_identity(extra, MODEL_TAGS, directory.name)
    hub_repo = _hub_dataset(dataset.get("reference"))
    modalities = [str(m) for m in config.get("modalities") or []]
    fusion = str(config.get("fusion"))
    split_rows, split_params = _split_rows(split)

    training_rows = [
        ("epochs completed", meta.get("epoch")),
        ("epochs configured", train_config.get("epochs")),
        ("batch size", train_config.get("batch_size")),
        ("learning rate (Adam)", train_config.get("lr")),
        ("seed", train_config.get("seed")),
        ("validation fraction", train_config.get("val_fraction")),
    ]
    context = {
        "license": license_id,
        "license_text": extra.get("license_text") or LICENSE_TEXT.get(
            license_id, f"Released under the license `{license_id}` (see the front matter)."),
        "tags": tags,
        "datasets": [hub_repo] if hub_repo else [],
        "title": extra.get("title") or f"{name}: a vision-and-touch representation for contact-rich manipulation",
        "description": extra.get("description") or (
            f"A self-supervised multimodal representation ({', '.join(modalities) or 'no modalities recorded'}; "
            f"{fusion} fusion; z of size {config.get('z_dim')}) trained on simulated peg insertion with a "
            "MuJoCo KUKA iiwa cell, following Lee et al. (ICRA 2019). Use it as a frozen encoder of "
            "observations for a policy."),
        "ref": ref,
        "format_version": meta.get("format_version"),
        "model": {
            "modalities": modalities,
            "modality_rows": [{"name": m, "text": _cell(_modality_text(m, config))} for m in modalities],
            "fusion": fusion,
            "fusion_text": _FUSION_TEXT.get(fusion, "see model_config in checkpoint.json"),
            "z_dim": config.get("z_dim"),
            "image_size": config.get("image_size"),
            "uses_images": any(m in modalities for m in _VISION),
            "objectives": _objectives(config),
        },
        "data": {
            "reference": dataset.get("reference"),
            "hub_repo": hub_repo,
            "immutable_id": dataset.get("immutable_id") or "not recorded",
            "split": split_rows,
            "split_params": split_params,
        },
        "training": {
            "epoch": meta.get("epoch"),
            "epochs": train_config.get("epochs"),
            "rows": [{"name": n, "value": _cell(_number(v))} for n, v in training_rows if v is not None],
            "code_version": _code_version(meta.get("code_version")),
        },
        "metrics": _metric_rows(meta.get("metrics")),
        "evaluation": _evaluation(read_eval(directory)),
        "files": _file_rows(directory, recorded),
    }
    return _environment().get_template(MODEL_TEMPLATE).render(**context)
