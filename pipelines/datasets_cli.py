"""`vt push`, `vt pull`, `vt datasets`: share dataset versions through the local store or the Hub.

Wired into pipelines/cli.py with ``register(subparsers, common)``. Each command prints a human-readable
summary and returns a dict (the caller prints it as the last JSON line with --json). Bad input (a bad
reference, a folder that is not a LeRobot dataset, a version that exists or does not) raises ValueError.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

REF_HELP = ("NAME@VERSION for the local store ($VT_HOME, default ~/.cache/vt), e.g. peg-insertion@v1; or "
            "hf:OWNER/NAME@REVISION for a dataset repo on the Hugging Face Hub, e.g. hf:my-org/peg-insertion@v1")


def _quiet_hub(args) -> None:
    if getattr(args, "quiet", False):
        from huggingface_hub.utils import disable_progress_bars

        disable_progress_bars()


def cmd_push(args) -> dict[str, Any]:
    from vtdata.store import LocalStore, parse_ref

    ref = parse_ref(args.ref)
    src = Path(args.dir).expanduser()
    if ref.is_local:
        if args.private:
            raise ValueError("--private applies to Hub references (hf:OWNER/NAME@REVISION) only")
        manifest = LocalStore().publish(src, ref.name, ref.version)
        print(f"published {ref} to the local store: {manifest['path']}")
        print(f"{manifest['total_episodes']} episodes, {manifest['total_frames']} frames, "
              f"{manifest['files']} files, {manifest['content_hash']}")
        return {"command": "push", "ref": str(ref), "target": "local", "path": manifest["path"],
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
    return {"command": "push", "ref": str(ref), "target": "hub", "immutable_id": result["commit"], **result}


def cmd_pull(args) -> dict[str, Any]:
    from vtdata.store import LocalStore, parse_ref, read_info

    ref = parse_ref(args.ref)
    to = Path(args.to).expanduser() if args.to else None
    if ref.is_local:
        store = LocalStore()
        if to is None:
            path, immutable_id = store.resolve(ref)
            note = "in the store (read-only; use --to DIR for a copy)"
        else:
            path, immutable_id = store.pull(ref, to)
            note = "copied out of the store"
        target = "local"
    else:
        from vtdata.hub import pull_dataset

        _quiet_hub(args)
        path, immutable_id = pull_dataset(ref.repo_id, ref.version, to)
        note = "in the Hugging Face cache (read-only; use --to DIR for a copy)" if to is None else "downloaded"
        target = "hub"
    info = read_info(path)
    print(f"{ref}: {path} ({note})")
    print(f"immutable id {immutable_id}; {info.get('total_episodes')} episodes, {info.get('total_frames')} frames, "
          f"LeRobot {info.get('codebase_version')}")
    return {"command": "pull", "ref": str(ref), "target": target, "path": str(path), "immutable_id": immutable_id,
            "total_episodes": info.get("total_episodes"), "total_frames": info.get("total_frames"),
            "codebase_version": info.get("codebase_version")}


def cmd_datasets(args) -> dict[str, Any]:
    from vtdata.store import IntegrityError, LocalStore

    store = LocalStore()
    manifests = store.list()
    rows = []
    for m in manifests:
        row = {key: m.get(key) for key in ("name", "version", "total_episodes", "total_frames", "content_hash",
                                            "created", "path", "codebase_version")}
        if args.verify:
            try:
                store.verify(m["name"], m["version"])
                row["verified"] = True
            except IntegrityError:
                row["verified"] = False
        rows.append(row)
    if not rows:
        print(f"no datasets in the local store ({store.root}); add one with: vt push DIR NAME@VERSION")
    else:
        header = ["dataset", "episodes", "frames", "hash", "created"] + (["verified"] if args.verify else [])
        table = [[f"{r['name']}@{r['version']}", str(r["total_episodes"]), str(r["total_frames"]),
                  str(r["content_hash"]).removeprefix("sha256:")[:12], str(r["created"])]
                 + ([("ok" if r["verified"] else "MODIFIED")] if args.verify else []) for r in rows]
        widths = [max(len(h), *(len(t[i]) for t in table)) for i, h in enumerate(header)]
        print("  ".join(h.ljust(w) for h, w in zip(header, widths)))
        for t in table:
            print("  ".join(c.ljust(w) for c, w in zip(t, widths)))
        print(f"{len(rows)} version(s) in {store.root}")
    result = {"command": "datasets", "home": str(store.home), "datasets": rows}
    if args.verify:
        result["all_verified"] = all(r["verified"] for r in rows)
    return result


PUSH_DESCRIPTION = """\
Publish a finalized LeRobot v3.0 dataset folder as an immutable version.

  NAME@VERSION            copy it into the local store ($VT_HOME, default ~/.cache/vt)
  hf:OWNER/NAME@REVISION  upload it to a dataset repo on the Hugging Face Hub, with a
                          dataset card (README.md) rendered from its metadata, in one
                          commit, then tag that commit REVISION

A version that exists already is never overwritten. The Hub is contacted only for hf:
references: HF_ENDPOINT (default https://huggingface.co), HF_TOKEN (write access).

examples:
  vt push out/peg-v1 peg-insertion@v1
  vt push out/peg-v1 hf:my-org/peg-insertion@v1 --private
"""

PULL_DESCRIPTION = """\
Print where a dataset version is and its immutable id (the content hash in the local
store, the commit sha on the Hub); with --to DIR, copy it into the new folder DIR.

  NAME@VERSION            a version in the local store (read in place, or copied out)
  hf:OWNER/NAME@REVISION  a tag, branch or commit sha of a dataset repo on the Hub,
                          downloaded into the Hugging Face cache (HF_HOME)

The Hub is contacted only for hf: references (HF_ENDPOINT, HF_TOKEN).

examples:
  vt pull peg-insertion@v1 --to /tmp/peg
  vt pull hf:my-org/peg-insertion@v1 --to /tmp/peg-hub
"""


def register(subparsers, common: argparse.ArgumentParser) -> None:
    """Add the `push`, `pull` and `datasets` subcommands to the `vt` parser."""
    raw = argparse.RawDescriptionHelpFormatter
    push = subparsers.add_parser("push", parents=[common], formatter_class=raw, description=PUSH_DESCRIPTION,
                                 help="publish a dataset version (local store or the Hub)")
    push.add_argument("dir", metavar="DIR", help="a finalized LeRobot v3.0 dataset folder (meta/info.json, data/, ...)")
    push.add_argument("ref", metavar="REF", help=REF_HELP)
    push.add_argument("--private", action="store_true", help="Hub only: create the repo private (if it is new)")
    push.add_argument("--license", default=None, help="Hub only: licence id for the card (default: mit, or "
                      "info.json's vt.license)")
    push.set_defaults(func=cmd_push)

    pull = subparsers.add_parser("pull", parents=[common], formatter_class=raw, description=PULL_DESCRIPTION,
                                 help="get a dataset version (local store or the Hub)")
    pull.add_argument("ref", metavar="REF", help=REF_HELP)
    pull.add_argument("--to", metavar="DIR", default=None,
                      help="copy the dataset into this new (or empty) folder instead of reading it in place")
    pull.set_defaults(func=cmd_pull)

    datasets = subparsers.add_parser(
        "datasets", parents=[common], help="list the dataset versions in the local store",
        description="List the versions in the local store ($VT_HOME/datasets, default ~/.cache/vt/datasets): "
                    "name@version, episodes, frames, content-hash prefix, creation time.")
    datasets.add_argument("--verify", action="store_true",
                          help="recompute every content hash and compare it with the manifest")
    datasets.set_defaults(func=cmd_datasets)
