"""Push and pull dataset versions to and from the Hugging Face Hub (huggingface_hub's HfApi).

A version on the Hub is a git tag on a dataset repo. ``push_dataset`` uploads the dataset and its card
in ONE commit on ``main`` and only then creates the tag: until the tag exists no version is visible,
and an existing tag is never moved (versions are immutable). ``pull_dataset`` downloads a revision
(tag, branch or commit sha) with ``snapshot_download``; the commit sha is the immutable id.

Trained models go the same way to *model* repos: ``push_model`` commits a model directory (checked
against its checkpoint.json) with its model card as README.md in one commit and tags it; ``pull_model``
downloads a revision and checks model.safetensors against the sha256 that checkpoint.json records.

The Hub is reached only when one of these functions is called. The endpoint comes from ``HF_ENDPOINT``
(read at call time; default https://huggingface.co), the token from ``HF_TOKEN`` or the saved login.
Nothing here validates the card against the public Hub (``RepoCard.validate()`` would post to
huggingface.co whatever HF_ENDPOINT says); ``create_commit`` itself checks README.md's front matter
with the endpoint it is pushing to.
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path
from typing import Any, Iterator

from .store import (
    StoreError,
    VersionExistsError,
    VersionNotFoundError,
    _dataset_files,
    _remove_tree,
    check_dataset_dir,
    content_hash,
    materialize,
    parse_ref,
)

REPO_TYPE = "dataset"
MODEL_REPO_TYPE = "model"
CARD_PATH = "README.md"
_SHA_RE = re.compile(r"[0-9a-f]{40}")


class HubError(StoreError):
    """A Hub operation failed (the message says what and where)."""


class HubUnreachableError(HubError, ConnectionError):
    """The Hub endpoint could not be reached, or offline mode is on."""


class HubRepoNotFoundError(VersionNotFoundError):
    """No repo of that type and id on the endpoint (or a private one the token cannot see)."""


def hub_endpoint(endpoint: str | None = None) -> str:
    """The endpoint the client uses: ``endpoint``, else ``$HF_ENDPOINT`` (read now), else the client's default."""
    if endpoint:
        return endpoint.rstrip("/")
    from huggingface_hub import constants

    return (os.environ.get("HF_ENDPOINT") or constants.ENDPOINT).rstrip("/")


def _cache_dir() -> str | None:
    """The hub cache from $HF_HUB_CACHE / $HF_HOME read now (huggingface_hub reads them at import)."""
    if os.environ.get("HF_HUB_CACHE"):
        return os.path.expanduser(os.environ["HF_HUB_CACHE"])
    if os.environ.get("HF_HOME"):
        return os.path.join(os.path.expanduser(os.environ["HF_HOME"]), "hub")
    return None


def _unreachable(endpoint: str, what: str, exc: BaseException | None) -> HubUnreachableError:
    cause = f" ({type(exc).__name__}: {exc})" if exc is not None else ""
    return HubUnreachableError(
        f"could not {what}: the Hub at {endpoint} is not reachable{cause}. vt contacts the Hub only when asked "
        "to (an hf:OWNER/NAME@REVISION reference); set HF_ENDPOINT to the Hub to use (default "
        "https://huggingface.co), HF_TOKEN to a token (with write access, to push), and unset HF_HUB_OFFLINE. "
        "Local datasets (NAME@VERSION) need no network.")


def _offline_requested() -> bool:
    from huggingface_hub import constants

    value = os.environ.get("HF_HUB_OFFLINE")
    if value is not None:
        return value.strip().upper() in ("1", "ON", "YES", "TRUE")
    return bool(constants.HF_HUB_OFFLINE)


@contextlib.contextmanager
def _hub_errors(endpoint: str, what: str) -> Iterator[None]:
    """Turn connection failures and auth errors of huggingface_hub/httpx into HubError with a clear message."""
    import httpx
    from huggingface_hub.errors import (
        GatedRepoError,
        HfHubHTTPError,
        LocalEntryNotFoundError,
        OfflineModeIsEnabled,
        RepositoryNotFoundError,
        RevisionNotFoundError,
    )

    if _offline_requested():
        raise _unreachable(endpoint, what, OfflineModeIsEnabled("HF_HUB_OFFLINE is set"))
    try:
        yield
    except StoreError:
        raise
    except (httpx.ConnectError, httpx.TimeoutException, OfflineModeIsEnabled) as exc:
        raise _unreachable(endpoint, what, exc) from exc
    except LocalEntryNotFoundError as exc:  # snapshot_download: Hub unreachable and nothing cached
        cause = exc.__cause__
        if cause is None or isinstance(cause, (httpx.ConnectError, httpx.TimeoutException, OfflineModeIsEnabled)):
            raise _unreachable(endpoint, what, cause or exc) from exc
        raise HubError(f"could not {what} at {endpoint}: {exc}") from exc
    except (RevisionNotFoundError, GatedRepoError):
        raise
    except RepositoryNotFoundError:
        raise
    except HfHubHTTPError as exc:
        status = exc.response.status_code if exc.response is not None else None
        if status in (401, 403):
            raise HubError(f"could not {what} at {endpoint}: not authorized (HTTP {status}); set HF_TOKEN to a "
                           "token with access (write access to push)") from exc
        raise HubError(f"could not {what} at {endpoint}: {exc}") from exc
    except httpx.HTTPError as exc:
        raise _unreachable(endpoint, what, exc) from exc
    except ConnectionError as exc:  # hf_xet (the large-file transfer) reports its HTTP failures this way
        raise HubError(f"could not {what} at {endpoint}: the large-file (Xet) transfer failed: {exc}") from exc


def _check_repo_version(repo_id: str, version: str) -> None:
    ref = parse_ref(f"hf:{repo_id}@{version}")  # raises ValueError with both accepted forms
    if ref.repo_id != repo_id or ref.version != version:
        raise ValueError(f"bad Hub reference hf:{repo_id}@{version}: surrounding whitespace")


def _api(endpoint: str, token: str | bool | None):
    from huggingface_hub import HfApi

    return HfApi(endpoint=endpoint, token=token, library_name="vt")


def list_tags(repo_id: str, *, token: str | bool | None = None, endpoint: str | None = None,
              repo_type: str = REPO_TYPE) -> dict[str, str]:
    """{tag: commit sha} of a dataset repo (``repo_type="model"``: of a model repo)."""
    endpoint = hub_endpoint(endpoint)
    with _hub_errors(endpoint, f"list the tags of {repo_id}"):
        refs = _api(endpoint, token).list_repo_refs(repo_id, repo_type=repo_type)
    return {tag.name: tag.target_commit for tag in refs.tags}


def _push_tree(src: Path, repo_id: str, version: str, card_text: str, *, repo_type: str, what: str,
               description: str, private: bool | None, token: str | bool | None, endpoint: str,
               commit_message: str | None) -> dict[str, Any]:
    """Commit the files of ``src`` (no dot-files, no ``images/``) + README.md = ``card_text`` to ``main`` of
    a ``repo_type`` repo in ONE commit (deleting what the previous head had and this version lacks), then
    tag the commit ``version``. Refuses an existing tag (or a branch of that name)."""
    from huggingface_hub import CommitOperationAdd, CommitOperationDelete
    from huggingface_hub.errors import HfHubHTTPError

    api = _api(endpoint, token)
    ref = f"hf:{repo_id}@{version}"

    with _hub_errors(endpoint, f"push {ref}"):
        api.create_repo(repo_id, repo_type=repo_type, private=private, exist_ok=True)
        refs = api.list_repo_refs(repo_id, repo_type=repo_type)
        tags = {t.name: t.target_commit for t in refs.tags}
        if version in tags:
            raise VersionExistsError(
                f"{ref} exists already on {endpoint} (tag {version!r} -> commit {tags[version]}); versions are "
                "immutable: push under a new version")
        branches = {b.name: b.target_commit for b in refs.branches}
        if version in branches:
            raise ValueError(f"{repo_id} on {endpoint} has a branch named {version!r}; a version tag of the same "
                             "name would be ambiguous: choose another version")
        head = branches.get("main")
        remote_files = set(api.list_repo_files(repo_id, repo_type=repo_type, revision=head)) if head else set()

        local = [(rel, path) for rel, path in _dataset_files(src) if rel != CARD_PATH]
        additions = [CommitOperationAdd(path_in_repo=rel, path_or_fileobj=str(path)) for rel, path in local]
        additions.append(CommitOperationAdd(path_in_repo=CARD_PATH, path_or_fileobj=card_text.encode("utf-8")))
        keep = {op.path_in_repo for op in additions}
        deletions = [CommitOperationDelete(path_in_repo=p) for p in sorted(remote_files)
                     if p not in keep and not p.split("/")[-1].startswith(".")]
        # create_commit, not upload_folder: with hf_xet installed, upload_folder (1.33) runs a pipelined
        # upload that may split a large folder over several commits; a version must be one commit.
        commit = api.create_commit(
            repo_id, operations=[*deletions, *additions], repo_type=repo_type, revision="main",
            parent_commit=head,
            commit_message=commit_message or f"vt: {what} version {version}",
            commit_description=description,
        )
        try:
            api.create_tag(repo_id, tag=version, revision=commit.oid, repo_type=repo_type,
                           tag_message=f"vt {what} version {version}")
        except HfHubHTTPError as exc:
            if exc.response is not None and exc.response.status_code == 409:
                raise VersionExistsError(f"{ref} was created on {endpoint} while this push ran; versions are "
                                         "immutable: push under a new version") from exc
            raise
    return {
        "ref": ref,
        "repo_id": repo_id,
        "repo_type": repo_type,
        "version": version,
        "commit": commit.oid,
        "commit_url": str(commit.commit_url),
        "endpoint": endpoint,
        "files": len(additions),
        "deleted": len(deletions),
        "source": str(src),
        "source_content_hash": content_hash(src),
    }


def push_dataset(src_dir: str | os.PathLike, repo_id: str, version: str, card_text: str, *,
                 private: bool | None = None, token: str | bool | None = None, endpoint: str | None = None,
                 commit_message: str | None = None) -> dict[str, Any]:
    """Push a finalized LeRobot v3.0 dataset to the Hub as the immutable version (tag) ``version``.

    Creates the dataset repo if needed (``private`` applies only then), refuses an existing tag, commits
    the dataset (without ``images/`` and dot-files) plus README.md = ``card_text`` in one commit on
    ``main`` (files of the previous head that are not in this dataset are deleted in the same commit, so
    the tagged snapshot is exactly this dataset), then tags that commit. Returns repo_id, version, commit.
    """
    _check_repo_version(repo_id, version)
    src = Path(src_dir).expanduser().resolve()
    info = check_dataset_dir(src)
    result = _push_tree(
        src, repo_id, version, card_text, repo_type=REPO_TYPE, what="dataset",
        description=(f"{info.get('total_episodes')} episodes, {info.get('total_frames')} frames, "
                     f"LeRobot {info.get('codebase_version')}; tagged {version}"),
        private=private, token=token, endpoint=hub_endpoint(endpoint), commit_message=commit_message)
    result.update(kind="dataset", total_episodes=info.get("total_episodes"),
                  total_frames=info.get("total_frames"))
    return result


def push_model(src_dir: str | os.PathLike, repo_id: str, version: str, card_text: str | None = None, *,
               private: bool | None = None, token: str | bool | None = None, endpoint: str | None = None,
               commit_message: str | None = None, card_extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Push a trained model directory to a Hub *model* repo as the immutable version (tag) ``version``.

    The directory is checked first (checkpoint.json + model.safetensors, every file checkpoint.json lists
    matching its sha256: vtdata.model_store.check_model_dir). The card (README.md) is ``card_text``; else
    the directory's own README.md; else ``render_model_card(src_dir, card_extra + repo_id/version)``.
    Everything goes in one commit on ``main``, which is then tagged, exactly as for datasets.
    """
    from .model_cards import render_model_card
    from .model_store import CARD_FILE, check_model_dir, model_summary

    _check_repo_version(repo_id, version)
    src = Path(src_dir).expanduser().resolve()
    meta = check_model_dir(src)
    card_source = "given"
    if card_text is None:
        if (src / CARD_FILE).is_file():
            card_text, card_source = (src / CARD_FILE).read_text(encoding="utf-8"), "directory"
        else:
            card_text, card_source = render_model_card(
                src, {**(card_extra or {}), "repo_id": repo_id, "version": version}), "rendered"
    summary = model_summary(meta)
    result = _push_tree(
        src, repo_id, version, card_text, repo_type=MODEL_REPO_TYPE, what="model",
        description=(f"epoch {summary['epoch']}, modalities {', '.join(summary['modalities'])}, "
                     f"{summary['fusion']} fusion, z {summary['z_dim']}; trained on "
                     f"{summary['dataset_reference'] or 'a dataset'} ({summary['dataset_immutable_id']}); "
                     f"tagged {version}"),
        private=private, token=token, endpoint=hub_endpoint(endpoint), commit_message=commit_message)
    result.update(kind="model", card=card_source, **summary)
    return result


def _download(repo_id: str, revision: str, *, repo_type: str, token: str | bool | None,
              endpoint: str) -> tuple[Path, str]:
    """snapshot_download a revision of a repo into the HF cache; (snapshot path, commit sha)."""
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import RepositoryNotFoundError, RevisionNotFoundError

    ref = f"hf:{repo_id}@{revision}"
    with _hub_errors(endpoint, f"pull {ref}"):
        try:
            path = Path(snapshot_download(repo_id, repo_type=repo_type, revision=revision, endpoint=endpoint,
                                          token=token, cache_dir=_cache_dir()))
        except RevisionNotFoundError:
            tags = sorted(list_tags(repo_id, token=token, endpoint=endpoint, repo_type=repo_type))
            listing = f"tags of {repo_id}: {', '.join(tags)}" if tags else f"{repo_id} has no tags (no versions)"
            raise VersionNotFoundError(f"{ref}: no revision {revision!r} in the {repo_type} repo on {endpoint}; "
                                       f"{listing}") from None
        except RepositoryNotFoundError:
            raise HubRepoNotFoundError(f"{ref}: no {repo_type} repo {repo_id} on {endpoint} (or it is private and "
                                       "the token, HF_TOKEN, has no access)") from None
        sha = path.name
        if not _SHA_RE.fullmatch(sha):
            sha = _api(endpoint, token).repo_info(repo_id, repo_type=repo_type, revision=revision).sha
    return path, sha


def pull_dataset(repo_id: str, revision: str, to_dir: str | os.PathLike | None = None, *,
                 token: str | bool | None = None, endpoint: str | None = None) -> tuple[Path, str]:
    """Download ``revision`` (tag, branch or commit sha) of a dataset repo; return (path, commit sha).

    Without ``to_dir`` the path is the snapshot in the Hugging Face cache (read it, do not edit it);
    with ``to_dir`` the snapshot is copied into that new folder (through a temporary sibling and an
    atomic rename; dot-files such as .gitattributes are left out).
    """
    _check_repo_version(repo_id, revision)
    endpoint = hub_endpoint(endpoint)
    path, sha = _download(repo_id, revision, repo_type=REPO_TYPE, token=token, endpoint=endpoint)
    if to_dir is None:
        return path, sha
    return materialize(path, to_dir), sha


def pull_model(repo_id: str, revision: str, to_dir: str | os.PathLike | None = None, *,
               token: str | bool | None = None, endpoint: str | None = None) -> tuple[Path, str]:
    """Download ``revision`` (tag, branch or commit sha) of a model repo; return (path, commit sha).

    The snapshot must be a vt model directory, and every file its checkpoint.json lists (model.safetensors
    always) must match the recorded sha256: else NotAModelError / ModelIntegrityError naming the file.
    ``to_dir`` as for :func:`pull_dataset`; the copy is checked again (and removed if it does not match).
    """
    from .model_store import check_model_dir

    _check_repo_version(repo_id, revision)
    endpoint = hub_endpoint(endpoint)
    path, sha = _download(repo_id, revision, repo_type=MODEL_REPO_TYPE, token=token, endpoint=endpoint)
    where = f"hf:{repo_id}@{revision} (commit {sha} on {endpoint})"
    _check_model_snapshot(path, where, check_model_dir)
    if to_dir is None:
        return path, sha
    target = materialize(path, to_dir)
    try:
        _check_model_snapshot(target, f"the copy of {where} in {target}", check_model_dir)
    except BaseException:
        _remove_tree(target)
        raise
    return target, sha


def _check_model_snapshot(path: Path, where: str, check) -> None:
    from .model_store import ModelIntegrityError, NotAModelError

    note = " (the version on the Hub is damaged or not a model: push a complete model directory under a new version)"
    try:
        check(path)
    except ModelIntegrityError as exc:
        raise ModelIntegrityError(f"{where}: {exc}{note}") from None
    except NotAModelError as exc:
        raise NotAModelError(f"{where} is not a complete vt model: {exc}{note}") from None
