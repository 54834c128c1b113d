"""`vt lineage ARTIFACT`: the chain of stages that made an artifact, back to its collection config.

Every stage that `vt run` completes writes a manifest (stage, config, input and output ids, code version,
time, figures) into its folder, and an entry in the lineage index of the local store
(``$VT_HOME/lineage/<hex of the artifact id>.json``: which manifests made an artifact with that id), so that
a store reference (``NAME@VERSION``) leads back to the run that published it.

ARTIFACT may be: a manifest.json; anything inside a stage's folder (a model directory, eval.json, ...);
a work directory (``runs/quickstart``: its final stage) or a spec file (its work directory's final stage);
a dataset or model reference ``NAME@VERSION`` in the local store; an id ``sha256:...``. A model or dataset
that no pipeline made is traced through its own metadata instead (a model's checkpoint.json names its
dataset; a vt dataset's meta/info.json holds the collection config and seed).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

MANIFEST = "manifest.json"


# --- the index -------------------------------------------------------------------------------------------
def index_dir() -> Path:
    from vtdata.store import default_home

    return default_home() / "lineage"


def _key(artifact_id: str) -> str:
    return artifact_id.split(":", 1)[-1][:64]


def index_manifest(path: Path, manifest: dict[str, Any]) -> None:
    """Record that the manifest at `path` made its output (best effort: the manifest itself is the record)."""
    from pipelines.run import read_json, write_json_atomic

    out = manifest["output"]
    file = index_dir() / f"{_key(out['id'])}.json"
    try:
        entry = read_json(file) or {"id": out["id"], "producers": []}
        producers = [p for p in entry["producers"] if p.get("manifest") != str(Path(path).resolve())]
        producers.append({"manifest": str(Path(path).resolve()), "stage": manifest["stage"],
                          "kind": manifest["kind"], "spec": manifest.get("spec"), "ref": out.get("ref"),
                          "finished": manifest.get("finished")})
        entry["producers"] = producers
        write_json_atomic(file, entry)
    except OSError:
        pass


def producers(artifact_id: str) -> list[dict[str, Any]]:
    from pipelines.run import read_json

    entry = read_json(index_dir() / f"{_key(artifact_id)}.json") or {}
    return [p for p in entry.get("producers", []) if Path(p["manifest"]).is_file()]


# --- finding the manifest of an artifact --------------------------------------------------------------------
class LineageError(ValueError):
    pass


def _final_manifest(workdir: Path, last_stage: str | None = None) -> Path | None:
    from pipelines.run import read_json

    run = read_json(workdir / "run.json") or {}
    if last_stage is None:
        final = run.get("final") or {}
        if final.get("manifest") and Path(final["manifest"]).is_file():
            return Path(final["manifest"])
        names = [s["stage"] for s in run.get("plan", [])]
    else:
        names = [last_stage]
    for name in reversed(names):
        pointer = read_json(workdir / "stages" / name / "latest.json")
        if pointer and (workdir / "stages" / name / pointer["dir"] / MANIFEST).is_file():
            return workdir / "stages" / name / pointer["dir"] / MANIFEST
    return None


def locate(artifact: str, workdir: str | None = None) -> Path | dict[str, Any]:
    """The manifest that made `artifact`, or (for artifacts no pipeline made) a chain node from metadata."""
    path = Path(artifact).expanduser()
    if path.exists():
        path = path.resolve()
        if path.is_file() and path.name == MANIFEST:
            return path
        if path.is_file() and path.suffix in (".yaml", ".yml"):
            from pipelines.run import default_workdir, load_spec

            spec = load_spec(path)
            wd = Path(workdir).expanduser() if workdir else default_workdir(spec)
            found = None
            for stage in reversed(spec.stages):
                found = _final_manifest(wd, stage.name)
                if found:
                    return found
            raise LineageError(f"{artifact}: no stage of {spec.name} has completed in {wd} yet (`vt run {artifact}`)")
        if path.is_dir() and (path / "run.json").is_file():
            found = _final_manifest(path)
            if found:
                return found
        for parent in [path, *path.parents]:  # inside a stage's folder
            if (parent / MANIFEST).is_file():
                return parent / MANIFEST
            if (parent / "run.json").is_file():
                break
        if path.is_dir() and (path / "checkpoint.json").is_file():
            from pipelines.stages import model_id

            return _by_id(model_id(path)) or model_node(path)
        if path.is_dir() and (path / "meta" / "info.json").is_file():
            from vtdata.store import content_hash

            return _by_id(content_hash(path)) or dataset_node(path)
        raise LineageError(f"{artifact}: not an artifact of a `vt run` (no {MANIFEST} above it), a trained model or "
                           f"a vt dataset")
    if artifact.startswith("sha256:"):
        found = _by_id(artifact)
        if found:
            return found
        raise LineageError(f"{artifact}: no `vt run` manifest in the lineage index ({index_dir()}) made this id")
    if "@" in artifact:
        from vtdata.model_store import ModelStore
        from vtdata.store import LocalStore, StoreError

        try:
            folder, digest = LocalStore().resolve(artifact)
            return _by_id(digest, ref=artifact) or dataset_node(Path(folder), ref=artifact)
        except (StoreError, ValueError):
            pass
        try:
            folder, _ = ModelStore().resolve(artifact)
            from pipelines.stages import model_id

            return _by_id(model_id(Path(folder))) or model_node(Path(folder), ref=artifact)
        except (StoreError, ValueError, OSError, KeyError) as exc:
            raise LineageError(f"{artifact}: not a dataset or model in the local store ({exc})") from None
    raise LineageError(f"{artifact}: no such file or folder, store reference NAME@VERSION or sha256 id")


def _by_id(artifact_id: str, ref: str | None = None) -> Path | None:
    found = producers(artifact_id)
    if ref:
        exact = [p for p in found if p.get("ref") == ref]
        found = exact or found
    return Path(found[-1]["manifest"]) if found else None


# --- the chain --------------------------------------------------------------------------------------------
def chain(manifest_path: Path, _seen: dict | None = None) -> dict[str, Any]:
    """A nested record: the manifest's stage, config, output, figures, and each input's own chain."""
    from pipelines.run import read_json

    seen = {} if _seen is None else _seen
    manifest_path = Path(manifest_path).resolve()
    if str(manifest_path) in seen:
        return {"same_as": seen[str(manifest_path)]}
    m = read_json(manifest_path)
    if m is None:
        raise LineageError(f"{manifest_path}: unreadable manifest")
    seen[str(manifest_path)] = f"{m['spec']}:{m['stage']}"
    node = {"stage": m["stage"], "kind": m["kind"], "spec": m.get("spec"), "manifest": str(manifest_path),
            "fingerprint": m["fingerprint"], "config": m.get("config"), "output": m["output"],
            "figures": m.get("figures", {}), "finished": m.get("finished"), "code_version": m.get("code_version"),
            "inputs": {}}
    for slot, rec in (m.get("inputs") or {}).items():
        if rec.get("manifest") and Path(rec["manifest"]).is_file():
            node["inputs"][slot] = chain(Path(rec["manifest"]), seen)
        else:
            node["inputs"][slot] = _external_node(rec)
    return node


def _external_node(rec: dict[str, Any]) -> dict[str, Any]:
    art = rec.get("artifact") or {}
    found = _by_id(art["id"], ref=art.get("ref")) if art.get("id") else None
    if found:
        return chain(found)
    path = Path(art["path"]) if art.get("path") else None
    if art.get("kind") == "model" and path and path.is_dir():
        return model_node(path, ref=art.get("ref"))
    if art.get("kind") == "dataset" and path and path.is_dir():
        return dataset_node(path, ref=art.get("ref"))
    return {"stage": None, "kind": art.get("kind", "?"), "output": art, "note": "made outside any vt run",
            "inputs": {}}


def dataset_node(path: Path, ref: str | None = None) -> dict[str, Any]:
    """A dataset no manifest covers: what its meta/info.json says about its collection."""
    from vtdata.merge import read_info
    from vtdata.store import content_hash

    info = read_info(Path(path))
    vt = info.get("vt") or {}
    node = {"stage": None, "kind": "dataset", "output": {"kind": "dataset", "id": content_hash(path),
                                                         "path": str(path), **({"ref": ref} if ref else {})},
            "note": "not made by a vt run: from its meta/info.json", "figures": {
                "episodes": info.get("total_episodes"), "frames": info.get("total_frames")}, "inputs": {}}
    if vt.get("config"):
        node["inputs"]["collection"] = {"stage": None, "kind": "collect", "config": vt["config"],
                                        "code_version": vt.get("code_version"), "note": "from meta/info.json",
                                        "output": {}, "inputs": {}}
    return node


def model_node(path: Path, ref: str | None = None) -> dict[str, Any]:
    """A model no manifest covers: what its checkpoint.json says about its training and dataset."""
    from pipelines.stages import model_id

    meta = json.loads((Path(path) / "checkpoint.json").read_text())
    ds = meta.get("dataset") or {}
    node = {"stage": None, "kind": "train-repr", "config": meta.get("train_config"),
            "output": {"kind": "model", "id": model_id(path), "path": str(path), **({"ref": ref} if ref else {})},
            "figures": {"epochs": meta.get("epoch")}, "code_version": meta.get("code_version"),
            "note": "not made by a vt run: from its checkpoint.json", "inputs": {}}
    found = _by_id(ds["immutable_id"], ref=ds.get("reference")) if ds.get("immutable_id") else None
    if found:
        node["inputs"]["dataset"] = chain(found)
    elif ds.get("path") and Path(ds["path"]).is_dir():
        node["inputs"]["dataset"] = dataset_node(Path(ds["path"]), ref=ds.get("reference"))
    else:
        node["inputs"]["dataset"] = {"stage": None, "kind": "dataset", "output": {"kind": "dataset",
                                     "id": ds.get("immutable_id"), "ref": ds.get("reference")},
                                     "note": "no longer on this machine", "inputs": {}}
    return node


def trace(artifact: str, workdir: str | None = None) -> dict[str, Any]:
    found = locate(artifact, workdir)
    return chain(found) if isinstance(found, Path) else found


# --- printing ---------------------------------------------------------------------------------------------------
_CONFIG_SHOWN = {
    "collect": ("policy", "pegs", "episodes", "seed", "max_steps", "image_size", "heuristic_share"),
    "train-repr": ("epochs", "batch_size", "lr", "seed"),
    "label": ("contact", "alignment"),
    "push": ("name", "version"),
}


def _config_text(kind: str, config: dict | None) -> str:
    if not config:
        return ""
    keys = _CONFIG_SHOWN.get(kind)
    shown = {k: config[k] for k in keys if k in config} if keys else config
    if kind == "train-repr" and isinstance(config.get("model"), dict):
        model = config["model"]
        shown["modalities"] = ",".join(model.get("modalities", []))
        shown["fusion"] = model.get("fusion")
        shown["z_dim"] = model.get("z_dim")
        shown["image_size"] = model.get("image_size")
    from pipelines.run import format_figures

    return format_figures(shown, limit=12)


def _where(out: dict[str, Any]) -> str:
    where = out.get("ref") or out.get("path") or ""
    ident = str(out.get("id") or "")
    return f"{where} ({ident[:19]})" if where else ident[:19]


def format_chain(node: dict[str, Any]) -> str:
    from pipelines.run import format_figures

    lines: list[str] = []

    def walk(n: dict[str, Any], slot: str | None, depth: int) -> None:
        pad = "    " * depth
        arrow = f"<- {slot}: " if slot else ""
        if "same_as" in n:
            lines.append(f"{pad}{arrow}(the same as {n['same_as']} above)")
            return
        title = f"{n['stage']} [{n['kind']}]" if n.get("stage") else f"[{n['kind']}]"
        spec = f" of {n['spec']}" if n.get("spec") else ""
        when = f", {n['finished']}" if n.get("finished") else ""
        where = _where(n.get("output") or {})
        lines.append(f"{pad}{arrow}{title}{spec}{when}" + (f": {where}" if where else ""))
        config = _config_text(n["kind"], n.get("config"))
        if config:
            lines.append(f"{pad}      config: {config}")
        if n.get("figures"):
            lines.append(f"{pad}      figures: {format_figures(n['figures'], 8)}")
        code = n.get("code_version") or {}
        if code and n["kind"] == "collect":
            lines.append(f"{pad}      code: vt {code.get('package')}, git {str(code.get('git_commit'))[:12]}"
                         + (" (dirty)" if code.get("git_dirty") else ""))
        if n.get("note"):
            lines.append(f"{pad}      ({n['note']})")
        for s, child in (n.get("inputs") or {}).items():
            walk(child, s, depth + 1)

    walk(node, None, 0)
    facts = summarize(node)
    if facts["datasets"] or facts["collections"]:
        lines.append("")
    for ds in facts["datasets"]:
        lines.append(f"dataset version: {ds['ref']} ({ds['id']})")
    for c in facts["collections"]:
        cfg = c["config"] or {}
        lines.append(f"collection: seed {cfg.get('seed')}, policy {cfg.get('policy')}, pegs "
                     f"{','.join(cfg.get('pegs') or [])}, {cfg.get('episodes')} episodes x <= {cfg.get('max_steps')} "
                     f"steps at {cfg.get('image_size')} px" + (f" (stage {c['stage']} of {c['spec']})" if c["stage"]
                                                             else f" ({c.get('note')})"))
    return "\n".join(lines)


def summarize(node: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """The dataset versions (store refs) and collection configs found along the chain."""
    datasets, collections = [], []

    def walk(n):
        if "same_as" in n:
            return
        out = n.get("output") or {}
        if out.get("kind") == "dataset" and out.get("ref") and out["ref"] not in [d["ref"] for d in datasets]:
            datasets.append({"ref": out["ref"], "id": out.get("id")})
        if n.get("kind") == "collect":
            collections.append({"stage": n.get("stage"), "spec": n.get("spec"), "config": n.get("config"),
                                "note": n.get("note")})
        for child in (n.get("inputs") or {}).values():
            walk(child)

    walk(node)
    return {"datasets": datasets, "collections": collections}


def relative(path: str, base: str | os.PathLike) -> str:
    try:
        return os.path.relpath(path, base)
    except ValueError:
        return path
