"""`vt push`, `vt pull`, `vt datasets`, `vt models`: share dataset and model versions (local store or Hub).

Wired into pipelines/cli.py with ``register(subparsers, common)``. Each command prints a human-readable
summary and returns a dict (the caller prints it as the last JSON line with --json); push and pull results
say ``"kind": "dataset"`` or ``"model"``. Bad input (a bad reference, a folder that is neither a LeRobot
dataset nor a trained model, a version that exists or does not, an ambiguous name) raises ValueError.

What is pushed is found from the folder: a trained model (``checkpoint.json``, the output of
``vt train-repr``) goes to ``<store>/models/`` or a Hub *model* repo, anything else is checked as a
LeRobot v3.0 dataset and goes to ``<store>/datasets/`` or a Hub *dataset* repo (``--kind`` forces one).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

KINDS = ("auto", "dataset", "model")
REF_HELP = ("NAME@VERSION for the local store ($VT_HOME, default ~/.cache/vt), e.g. peg-insertion@v1; or "
            "hf:OWNER/NAME@REVISION for a dataset or model repo on the Hugging Face Hub, e.g. "
            "hf:my-org/peg-insertion@v1")


def _quiet_hub(args) -> None:
    if getattr(args, "quiet", False):
        from huggingface_hub.utils import disable_progress_bars

        disable_progress_bars()


def _print_table(header: list[str], table: list[list[str]]) -> None:
    widths = [max(len(h), *(len(t[i]) for t in table)) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)))
    for t in table:
        print("  ".join(c.ljust(w) for c, w in zip(t, widths)))


def _short(digest: Any) -> str:
    return str(digest).removeprefix("sha256:")[:12]


def _model_line(summary: dict[str, Any]) -> str:
    dataset = summary.get("dataset_reference") or "an unreferenced dataset"
    return (f"epoch {summary.get('epoch')}, modalities {', '.join(summary.get('modalities') or [])}, "
            f"{summary.get('fusion')} fusion, z {summary.get('z_dim')}; trained on {dataset} "
            f"({summary.get('dataset_immutable_id')})")


# --- push ------------------------------------------------------------------------------------------
def _push_kind(src: Path, requested: str) -> str:
    if requested in ("dataset", "model"):
        return requested
    from vtdata.model_store import is_model_dir

    return "model" if is_model_dir(src) else "dataset"


def cmd_push(args) -> dict[str, Any]:
    from vtdata.store import NotALeRobotDatasetError, parse_ref

    ref = parse_ref(args.ref)
    src = Path(args.dir).expanduser()
    if ref.is_local and args.private:
        raise ValueError("--private applies to Hub references (hf:OWNER/NAME@REVISION) only")
    requested = getattr(args, "kind", "auto")
    kind = _push_kind(src, requested)
    if kind == "model":
        return _push_model(args, ref, src)
    try:
        return _push_dataset(args, ref, src)
    except NotALeRobotDatasetError as exc:
        if requested == "auto" and src.is_dir() and not (src / "meta" / "info.json").exists():
            raise NotALeRobotDatasetError(f"{exc}; nor is it a trained model (no checkpoint.json): vt push takes a "
                                          "LeRobot v3.0 dataset folder or a `vt train-repr` output folder") from None
        raise


def _push_dataset(args, ref, src: Path) -> dict[str, Any]:
    from vtdata.store import LocalStore

    if ref.is_local:
        manifest = LocalStore().publish(src, ref.name, ref.version)
        print(f"published {ref} to the local store: {manifest['path']}")
        print(f"{manifest['total_episodes']} episodes, {manifest['total_frames']} frames, "
              f"{manifest['files']} files, {manifest['content_hash']}")
        return {"command": "push", "kind": "dataset", "ref": str(ref), "target": "local", "path": manifest["path"],
                "immutable_id": manifest["content_hash"], "manifest": manifest}

    from vtdata.cards import render_dataset_card
    from vtdata.hub import push_dataset

    _quiet_hub(args)
    extra: dict[str, Any] = {"repo_id": ref.repo_id, "version": ref.version}
    if args.license:
        extra["license"] = args.license
    card = render_dataset_card(src, extra)
    result = push_dataset(src, ref.repo_id, ref.version, card, private=True if args.private else None)
    print(f"pushed {ref} to {result['endpoint']}: commit {result['commit']} tagged {ref.version}")
    print(f"{result['total_episodes']} episodes, {result['total_frames']} frames, {result['files']} files "
          f"(with README.md, the dataset card)")
    return {"command": "push", "target": "hub", "immutable_id": result["commit"], **result,
            "kind": "dataset", "ref": str(ref)}


def _push_model(args, ref, src: Path) -> dict[str, Any]:
    from vtdata.model_store import ModelStore

    card_extra = {"license": args.license} if args.license else {}
    if ref.is_local:
        manifest = ModelStore().publish(src, ref.name, ref.version, card_extra=card_extra)
        print(f"published model {ref} to the local store: {manifest['path']}")
        print(f"{_model_line(manifest)}; {manifest['files']} files, {manifest['content_hash']}"
              + (" (README.md model card written)" if manifest.get("card_written_by_store") else ""))
        return {"command": "push", "kind": "model", "ref": str(ref), "target": "local", "path": manifest["path"],
                "immutable_id": manifest["content_hash"], "manifest": manifest}

    from vtdata.hub import push_model

    _quiet_hub(args)
    result = push_model(src, ref.repo_id, ref.version, private=True if args.private else None,
                        card_extra=card_extra)
    print(f"pushed model {ref} to {result['endpoint']}: commit {result['commit']} tagged {ref.version}")
    card = {"rendered": "rendered from checkpoint.json", "directory": "the folder's own"}.get(result["card"], "given")
    print(f"{_model_line(result)}; {result['files']} files (with README.md, the model card: {card})")
    return {"command": "push", "target": "hub", "immutable_id": result["commit"], **result,
            "kind": "model", "ref": str(ref)}


# --- pull ------------------------------------------------------------------------------------------
def _local_kind(ref, kind: str) -> str:
    """Which namespace of the local store a NAME@VERSION names (``--kind auto``: wherever NAME exists)."""
    if kind in ("dataset", "model"):
        return kind
    from vtdata.model_store import ModelStore
    from vtdata.store import LocalStore, VersionNotFoundError

    datasets, models = LocalStore(), ModelStore()
    in_datasets, in_models = bool(datasets.versions(ref.name)), bool(models.versions(ref.name))
    if in_datasets and in_models:
        raise ValueError(f"{ref.name!r} names both a dataset ({', '.join(datasets.versions(ref.name))}) and a model "
                         f"({', '.join(models.versions(ref.name))}) in the local store ({datasets.home}); say which "
                         f"with --kind dataset or --kind model")
    if in_models:
        return "model"
    if in_datasets:
        return "dataset"
    listing = []
    for store in (datasets, models):
        names = [n for n in store.names() if store.versions(n)]
        listing.append(f"{store.KIND}s: {', '.join(names) if names else 'none'}")
    raise VersionNotFoundError(f"{ref} is not in the local store ({datasets.home}): no dataset or model named "
                               f"{ref.name!r}; {'; '.join(listing)}")


def _pull_hub(ref, to: Path | None, kind: str) -> tuple[str, Path, str]:
    """(kind, path, commit sha); ``auto``: the dataset repo first, then the model repo of the same id."""
    from vtdata.hub import HubRepoNotFoundError, hub_endpoint, pull_dataset, pull_model
    from vtdata.store import VersionNotFoundError

    if kind == "dataset":
        return ("dataset", *pull_dataset(ref.repo_id, ref.version, to))
    if kind == "model":
        return ("model", *pull_model(ref.repo_id, ref.version, to))
    try:
        return ("dataset", *pull_dataset(ref.repo_id, ref.version, to))
    except VersionNotFoundError as dataset_error:
        try:
            return ("model", *pull_model(ref.repo_id, ref.version, to))
        except HubRepoNotFoundError:
            if isinstance(dataset_error, HubRepoNotFoundError):
                raise HubRepoNotFoundError(
                    f"{ref}: no dataset repo and no model repo {ref.repo_id} on {hub_endpoint()} (or they are "
                    "private and the token, HF_TOKEN, has no access)") from None
            raise dataset_error from None
        except VersionNotFoundError as model_error:
            if isinstance(dataset_error, HubRepoNotFoundError):
                raise
            raise VersionNotFoundError(f"{dataset_error}; and {model_error}") from None


def cmd_pull(args) -> dict[str, Any]:
    from vtdata.model_store import ModelStore
    from vtdata.store import LocalStore, VersionNotFoundError, parse_ref

    ref = parse_ref(args.ref)
    to = Path(args.to).expanduser() if args.to else None
    requested = getattr(args, "kind", "auto")
    if ref.is_local:
        kind = _local_kind(ref, requested)
        store, other = (ModelStore(), LocalStore()) if kind == "model" else (LocalStore(), ModelStore())
        try:
            if to is None:
                path, immutable_id = store.resolve(ref)
                note = "in the store (read-only; use --to DIR for a copy)"
            else:
                path, immutable_id = store.pull(ref, to)
                note = "copied out of the store"
        except VersionNotFoundError as exc:
            if other.versions(ref.name):
                raise VersionNotFoundError(f"{exc}; {ref.name!r} is a {other.KIND} in the local store too "
                                           f"({', '.join(other.versions(ref.name))}): try --kind {other.KIND}") from None
            raise
        target = "local"
    else:
        _quiet_hub(args)
        kind, path, immutable_id = _pull_hub(ref, to, requested)
        note = "in the Hugging Face cache (read-only; use --to DIR for a copy)" if to is None else "downloaded"
        target = "hub"
    result = {"command": "pull", "kind": kind, "ref": str(ref), "target": target, "path": str(path),
              "immutable_id": immutable_id}
    if kind == "model":
        from vtdata.model_store import check_model_dir, model_summary

        summary = model_summary(check_model_dir(path))
        print(f"model {ref}: {path} ({note})")
        print(f"immutable id {immutable_id}; {_model_line(summary)}")
        print(f"load it with: FrozenEncoder({str(path)!r}) (from vtmodels.train import FrozenEncoder)")
        result.update(summary)
        return result

    from vtdata.store import read_info

    info = read_info(path)
    print(f"{ref}: {path} ({note})")
    print(f"immutable id {immutable_id}; {info.get('total_episodes')} episodes, {info.get('total_frames')} frames, "
          f"LeRobot {info.get('codebase_version')}")
    result.update(total_episodes=info.get("total_episodes"), total_frames=info.get("total_frames"),
                  codebase_version=info.get("codebase_version"))
    return result


# --- listings --------------------------------------------------------------------------------------
def _listing(store, keys: tuple[str, ...], verify: bool) -> list[dict[str, Any]]:
    """One row per stored version (the manifest's `keys`), with "verified" when asked (a store of either kind)."""
    from vtdata.store import IntegrityError

    rows = []
    for m in store.list():
        row = {key: m.get(key) for key in keys}
        if verify:
            try:
                store.verify(m["name"], m["version"])
                row["verified"] = True
            except IntegrityError:
                row["verified"] = False
        rows.append(row)
    return rows


def cmd_datasets(args) -> dict[str, Any]:
    from vtdata.store import LocalStore

    store = LocalStore()
    rows = _listing(store, ("name", "version", "total_episodes", "total_frames", "content_hash", "created", "path",
                            "codebase_version"), args.verify)
    if not rows:
        print(f"no datasets in the local store ({store.root}); add one with: vt push DIR NAME@VERSION")
    else:
        header = ["dataset", "episodes", "frames", "hash", "created"] + (["verified"] if args.verify else [])
        table = [[f"{r['name']}@{r['version']}", str(r["total_episodes"]), str(r["total_frames"]),
                  _short(r["content_hash"]), str(r["created"])]
                 + ([("ok" if r["verified"] else "MODIFIED")] if args.verify else []) for r in rows]
        _print_table(header, table)
        print(f"{len(rows)} version(s) in {store.root}")
    result = {"command": "datasets", "home": str(store.home), "datasets": rows}
    if args.verify:
        result["all_verified"] = all(r["verified"] for r in rows)
    return result


def cmd_models(args) -> dict[str, Any]:
    from vtdata.model_store import ModelStore

    store = ModelStore()
    rows = _listing(store, ("name", "version", "epoch", "modalities", "fusion", "z_dim", "image_size",
                            "dataset_reference", "dataset_immutable_id", "content_hash", "created", "path"),
                    args.verify)
    if not rows:
        print(f"no models in the local store ({store.root}); add one with: vt push MODEL_DIR NAME@VERSION "
              "(MODEL_DIR: the output folder of vt train-repr)")
    else:
        header = ["model", "epoch", "modalities", "fusion", "z", "dataset", "hash", "created"] + (
            ["verified"] if args.verify else [])
        table = [[f"{r['name']}@{r['version']}", str(r["epoch"]), ",".join(r["modalities"] or []), str(r["fusion"]),
                  str(r["z_dim"]), str(r["dataset_reference"] or _short(r["dataset_immutable_id"])),
                  _short(r["content_hash"]), str(r["created"])]
                 + ([("ok" if r["verified"] else "MODIFIED")] if args.verify else []) for r in rows]
        _print_table(header, table)
        print(f"{len(rows)} version(s) in {store.root}")
    result = {"command": "models", "home": str(store.home), "models": rows}
    if args.verify:
        result["all_verified"] = all(r["verified"] for r in rows)
    return result


PUSH_DESCRIPTION = """\
Publish a folder as an immutable version: a finalized LeRobot v3.0 dataset, or a
trained model (the output folder of `vt train-repr`: checkpoint.json, model.safetensors,
...), found from the folder (checkpoint.json means a model; --kind forces one).

  NAME@VERSION            copy it into the local store ($VT_HOME, default ~/.cache/vt):
                          datasets/NAME/VERSION or models/NAME/VERSION
  hf:OWNER/NAME@REVISION  upload it to a dataset repo (a model: a model repo) on the
                          Hugging Face Hub, with a card (README.md) rendered from its
                          metadata, in one commit, then tag that commit REVISION

A model's files must match the sha256 that checkpoint.json records; the stored copy gets
a README.md model card if the folder has none. A version that exists already is never
overwritten. The Hub is contacted only for hf: references: HF_ENDPOINT (default
https://huggingface.co), HF_TOKEN (write access).

examples:
  vt push out/peg-v1 peg-insertion@v1
  vt push out/peg-v1 hf:my-org/peg-insertion@v1 --private
  vt push runs/repr-1 peg-encoder@v1
  vt push runs/repr-1 hf:my-org/peg-encoder@v1
"""

PULL_DESCRIPTION = """\
Print where a dataset or model version is and its immutable id (the content hash in the
local store, the commit sha on the Hub); with --to DIR, copy it into the new folder DIR.

  NAME@VERSION            a version in the local store (read in place, or copied out);
                          --kind auto looks for NAME among the datasets and the models
                          (a NAME that is both needs --kind dataset or --kind model)
  hf:OWNER/NAME@REVISION  a tag, branch or commit sha of a repo on the Hub, downloaded
                          into the Hugging Face cache (HF_HOME); --kind auto tries the
                          dataset repo first, then the model repo

A model's model.safetensors is checked against the sha256 in its checkpoint.json. The
Hub is contacted only for hf: references (HF_ENDPOINT, HF_TOKEN).

examples:
  vt pull peg-insertion@v1 --to /tmp/peg
  vt pull hf:my-org/peg-insertion@v1 --to /tmp/peg-hub
  vt pull hf:my-org/peg-encoder@v1 --kind model --to /tmp/encoder
"""


def register(subparsers, common: argparse.ArgumentParser) -> None:
    """Add the `push`, `pull`, `datasets` and `models` subcommands to the `vt` parser."""
    raw = argparse.RawDescriptionHelpFormatter
    push = subparsers.add_parser("push", parents=[common], formatter_class=raw, description=PUSH_DESCRIPTION,
                                 help="publish a dataset or model version (local store or the Hub)")
    push.add_argument("dir", metavar="DIR", help="a finalized LeRobot v3.0 dataset folder (meta/info.json, data/, "
                      "...) or a trained model folder (checkpoint.json, model.safetensors, ...)")
    push.add_argument("ref", metavar="REF", help=REF_HELP)
    push.add_argument("--kind", choices=KINDS, default="auto",
                      help="what DIR is (default auto: a model if it has checkpoint.json, else a dataset)")
    push.add_argument("--private", action="store_true", help="Hub only: create the repo private (if it is new)")
    push.add_argument("--license", default=None, help="licence id for the card (default: mit, or, for a "
                      "dataset, meta/vt.json's license); datasets: Hub only")
    push.set_defaults(func=cmd_push)

    pull = subparsers.add_parser("pull", parents=[common], formatter_class=raw, description=PULL_DESCRIPTION,
                                 help="get a dataset or model version (local store or the Hub)")
    pull.add_argument("ref", metavar="REF", help=REF_HELP)
    pull.add_argument("--to", metavar="DIR", default=None,
                      help="copy the version into this new (or empty) folder instead of reading it in place")
    pull.add_argument("--kind", choices=KINDS, default="auto",
                      help="dataset or model (default auto: local store, wherever NAME exists, an error if in "
                           "both; Hub, the dataset repo first, then the model repo)")
    pull.set_defaults(func=cmd_pull)

    datasets = subparsers.add_parser(
        "datasets", parents=[common], help="list the dataset versions in the local store",
        description="List the dataset versions in the local store ($VT_HOME/datasets, default "
                    "~/.cache/vt/datasets): name@version, episodes, frames, content-hash prefix, creation time. "
                    "Trained models are listed by `vt models`.")
    datasets.add_argument("--verify", action="store_true",
                          help="recompute every content hash and compare it with the manifest")
    datasets.set_defaults(func=cmd_datasets)

    models = subparsers.add_parser(
        "models", parents=[common], help="list the model versions in the local store",
        description="List the trained-model versions in the local store ($VT_HOME/models, default "
                    "~/.cache/vt/models): name@version, epoch, modalities, fusion, z size, training dataset, "
                    "content-hash prefix, creation time. Datasets are listed by `vt datasets`.")
    models.add_argument("--verify", action="store_true",
                        help="recompute every content hash and compare it with the manifest")
    models.set_defaults(func=cmd_models)
