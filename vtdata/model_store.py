"""Trained models in the local store, and the checks that make a directory a publishable model.

A trained model is the output directory of ``vtmodels.train.train`` (``vt train-repr --out DIR``):
``checkpoint.json`` (configs, normalization, dataset id, split, latest metrics and the sha256 of the
binary files), ``model.safetensors``, ``optimizer.pt``, ``metrics.jsonl``, ``loss_curves.png`` and
optionally ``flow_examples.png``, ``eval.json`` and ``README.md`` (the model card).

A trained *policy* (``vt train-policy --out DIR``, :mod:`vtrl.policy`) is carried the same way: its
checkpoint.json says ``"kind": "policy"`` and has ``policy_config`` instead of ``model_config``; its
``files`` list model.safetensors (the policy network), trpo.zip, train_state.pt and the copied encoder
(encoder/...), all checked like a representation's. Its README.md (the card) is written by training.

The store keeps model versions beside the datasets, with the same guarantees (immutable versions, copy to
a temporary folder + fsync + rename, manifest written last, one lock per name, content hash)::

    <home>/models/<NAME>/<VERSION>/        the model directory (files read-only)
    <home>/models/<NAME>/<VERSION>.json    its manifest ("kind": "model")

Publishing checks every file that checkpoint.json["files"] lists (``model.safetensors`` always) against
its recorded sha256, on the source and again on the copy, and writes ``README.md`` (the model card,
:func:`vtdata.model_cards.render_model_card`) into the stored copy when the source has none.

Nothing here imports torch.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from .store import (
    HASH_PREFIX,
    IntegrityError,
    LocalStore,
    StoreError,
    _check_name_version,
)

CHECKPOINT_FILE = "checkpoint.json"
WEIGHTS_FILE = "model.safetensors"
CARD_FILE = "README.md"
EVAL_FILE = "eval.json"
MODEL_MARKERS = (CHECKPOINT_FILE, WEIGHTS_FILE)
POLICY_KIND = "policy"  # checkpoint.json["kind"] of a policy directory (vtrl.policy); else a representation

_FIX = ("re-copy the complete training output directory (each epoch's save writes the binary files and then "
        "checkpoint.json, which records their sha256), or continue the run with `vt train-repr --out DIR "
        "--resume` so that it saves a consistent checkpoint again")


class NotAModelError(StoreError, ValueError):
    """A directory that is not a complete vt model directory (checkpoint.json + model.safetensors)."""


class ModelIntegrityError(IntegrityError, ValueError):
    """A model file whose sha256 differs from the one checkpoint.json records."""


def is_model_dir(path: str | os.PathLike) -> bool:
    """Whether ``path`` looks like a trained model (has checkpoint.json); :func:`check_model_dir` checks it."""
    return (Path(path) / CHECKPOINT_FILE).is_file()


def file_sha256(path: str | os.PathLike) -> str:
    """``sha256:<hex>`` of a file's bytes (the form checkpoint.json["files"] uses)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return HASH_PREFIX + digest.hexdigest()


def read_checkpoint(directory: str | os.PathLike) -> dict[str, Any]:
    """checkpoint.json of a model directory, as a dict; NotAModelError naming the problem otherwise."""
    root = Path(directory)
    path = root / CHECKPOINT_FILE
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise NotAModelError(
            f"{root} is not a vt model directory: no {CHECKPOINT_FILE} (a trained model is the output folder of "
            f"`vt train-repr --out DIR`: {CHECKPOINT_FILE} + {WEIGHTS_FILE}, ...)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise NotAModelError(f"{root}: {CHECKPOINT_FILE} is unreadable ({exc}); {_FIX}") from None
    if not isinstance(meta, dict):
        raise NotAModelError(f"{root}: {CHECKPOINT_FILE} is not a JSON object; {_FIX}")
    return meta


def read_eval(directory: str | os.PathLike) -> Any | None:
    """eval.json of a model directory if there is one (None when absent or unreadable)."""
    path = Path(directory) / EVAL_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def verify_model_files(directory: str | os.PathLike, checkpoint: dict[str, Any] | None = None,
                       *, where: str | None = None) -> dict[str, str]:
    """Check every file checkpoint.json["files"] lists against its sha256; return {file: sha256}.

    ``model.safetensors`` must be listed and present. A missing file raises NotAModelError, a different
    sha256 ModelIntegrityError; both name the file and say how to fix it. ``where`` names the directory
    in messages (default: its path).
    """
    root = Path(directory)
    label = where or str(root)
    meta = checkpoint if checkpoint is not None else read_checkpoint(root)
    files = meta.get("files")
    if not isinstance(files, dict) or not isinstance(files.get(WEIGHTS_FILE), str):
        raise NotAModelError(f"{label}: {CHECKPOINT_FILE} records no sha256 for {WEIGHTS_FILE} (no \"files\": "
                             f"{{\"{WEIGHTS_FILE}\": \"sha256:...\"}}); it was not written by vtmodels.train; {_FIX}")
    checked: dict[str, str] = {}
    for rel in [WEIGHTS_FILE] + sorted(k for k in files if k != WEIGHTS_FILE):
        expected = files[rel]
        if not isinstance(rel, str) or rel.startswith("/") or ".." in Path(rel).parts:
            raise NotAModelError(f"{label}: {CHECKPOINT_FILE} lists a bad file name {rel!r}")
        path = root / rel
        if not path.is_file():
            raise NotAModelError(f"{label}: {rel} is missing ({CHECKPOINT_FILE} records {expected}); {_FIX}")
        actual = file_sha256(path)
        if actual != expected:
            raise ModelIntegrityError(
                f"{label}: {rel} does not match {CHECKPOINT_FILE}: its sha256 is {actual}, {CHECKPOINT_FILE} "
                f"records {expected} (the file was modified, replaced or truncated after training saved it); "
                f"{_FIX}")
        checked[rel] = actual
    return checked


def check_model_dir(path: str | os.PathLike) -> dict[str, Any]:
    """Check that ``path`` is a complete trained model; return its checkpoint.json.

    A model directory has checkpoint.json (with ``model_config`` and ``files``) and model.safetensors;
    every file in checkpoint.json["files"] must be present with the recorded sha256.
    """
    root = Path(path)
    if not root.exists():
        raise NotAModelError(f"{root} does not exist")
    if not root.is_dir():
        raise NotAModelError(f"{root} is not a directory")
    meta = read_checkpoint(root)
    if not (root / WEIGHTS_FILE).is_file():
        recorded = (meta.get("files") or {}).get(WEIGHTS_FILE) if isinstance(meta.get("files"), dict) else None
        raise NotAModelError(f"{root}: {WEIGHTS_FILE} is missing"
                             + (f" ({CHECKPOINT_FILE} records {recorded})" if recorded else "") + f"; {_FIX}")
    if meta.get("kind") == POLICY_KIND:  # a policy (`vt train-policy`): policy_config instead of model_config
        if not isinstance(meta.get("policy_config"), dict):
            raise NotAModelError(f"{root}: {CHECKPOINT_FILE} of a policy has no \"policy_config\" object; "
                                 f"re-copy the complete `vt train-policy` output directory")
    elif not isinstance(meta.get("model_config"), dict):
        raise NotAModelError(f"{root}: {CHECKPOINT_FILE} has no \"model_config\" object; {_FIX}")
    verify_model_files(root, meta)
    return meta


def model_summary(meta: dict[str, Any]) -> dict[str, Any]:
    """The figures of a checkpoint.json that manifests, CLI results and listings show."""
    if meta.get("kind") == POLICY_KIND:
        return policy_summary(meta)
    model = meta.get("model_config") or {}
    dataset = meta.get("dataset") or {}
    split = meta.get("split") or {}
    files = meta.get("files") or {}
    return {
        "format_version": meta.get("format_version"),
        "epoch": meta.get("epoch"),
        "modalities": list(model.get("modalities") or []),
        "fusion": model.get("fusion"),
        "z_dim": model.get("z_dim"),
        "image_size": model.get("image_size"),
        "dataset_reference": dataset.get("reference"),
        "dataset_immutable_id": dataset.get("immutable_id"),
        "train_episodes": len(split.get("train") or []),
        "val_episodes": len(split.get("val") or []),
        "weights_sha256": files.get(WEIGHTS_FILE),
        "metrics": meta.get("metrics"),
    }


def policy_summary(meta: dict[str, Any]) -> dict[str, Any]:
    """model_summary's figures for a policy directory (``"kind": "policy"``, written by vtrl.policy): the
    encoder's modalities / z / image size and dataset, plus the peg and the training progress."""
    encoder = meta.get("encoder") or {}
    model = encoder.get("model_config") or {}
    progress = meta.get("progress") or {}
    files = meta.get("files") or {}
    privileged = encoder.get("kind") == "privileged"
    return {
        "model_kind": POLICY_KIND,  # not "kind": manifests and push results use that for "model"
        "format_version": meta.get("format_version"),
        "epoch": progress.get("updates"),
        "modalities": ["privileged-state"] if privileged else list(model.get("modalities") or []),
        "fusion": "none" if privileged else model.get("fusion"),
        "z_dim": (meta.get("observation") or {}).get("dim") if privileged else model.get("z_dim"),
        "image_size": meta.get("image_size"),
        "dataset_reference": encoder.get("dataset_reference"),
        "dataset_immutable_id": encoder.get("dataset_immutable_id"),
        "train_episodes": progress.get("episodes"),
        "val_episodes": 0,
        "weights_sha256": files.get(WEIGHTS_FILE),
        "encoder_weights_sha256": encoder.get("weights_sha256"),
        "peg": meta.get("peg"),
        "metrics": meta.get("metrics"),
    }


def _write_synced(path: Path, text: str) -> None:
    with open(path, "x", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())


class ModelStore(LocalStore):
    """Immutable model versions under ``<home>/models/<NAME>/<VERSION>/`` (same layout as datasets)."""

    NAMESPACE = "models"
    KIND = "model"

    def publish(self, src_dir: str | os.PathLike, name: str, version: str, *,
                card_extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Copy a trained model directory into the store as ``name@version``; return its manifest.

        Checks the files against checkpoint.json (before copying and on the copy); writes README.md (the
        model card, rendered with ``card_extra``) into the stored copy if the source has none. The copy is
        renamed into place and the manifest written last; an existing version is never overwritten.
        """
        _check_name_version(name, version)
        src = Path(src_dir).expanduser().resolve()
        meta = check_model_dir(src)
        card_written = {"value": False}

        def finish(tmp: Path) -> None:
            verify_model_files(tmp, meta, where=f"the copy of {src}")
            if not (tmp / CARD_FILE).exists():
                from .model_cards import render_model_card

                extra = {"ref": f"{name}@{version}", "name": name, **(card_extra or {})}
                _write_synced(tmp / CARD_FILE, render_model_card(tmp, extra))
                card_written["value"] = True

        return self._publish_tree(src, name, version, finish=finish, describe=lambda _tmp: {
            **model_summary(meta),
            "card": CARD_FILE,
            "card_written_by_store": card_written["value"],
        })
