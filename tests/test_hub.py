"""Hub push/pull through the real huggingface_hub client against a loopback Hub, and the dataset card.

Nothing leaves the machine: HF_ENDPOINT (and huggingface_hub's import-time ENDPOINT) point at the
loopback server, every non-loopback connection is refused (and recorded: the module fails if anything
even tried), HF_HOME / the hub cache are temporary, HF_TOKEN is a dummy.
"""

from __future__ import annotations

import json
import re
import shutil
import socket
from pathlib import Path

import pytest
import yaml

from hub_server import HubServer, guard_network, isolate_hf_caches
from test_store import EPISODES, FRAMES, VT_INFO, build_dataset, other, run_cli, tiny  # noqa: F401 (fixtures)

SHA = re.compile(r"[0-9a-f]{40}")


@pytest.fixture(scope="module")
def hub(tmp_path_factory):
    from huggingface_hub import constants

    hf_home = tmp_path_factory.mktemp("hf-home")
    with pytest.MonkeyPatch.context() as mp, HubServer(lifetime_s=900) as server:
        blocked = guard_network(mp)
        mp.setenv("HF_ENDPOINT", server.url)
        mp.setenv("HF_HOME", str(hf_home))
        mp.setenv("HF_HUB_CACHE", str(hf_home / "hub"))
        mp.setenv("HF_TOKEN", "hf_loopback_dummy_token")
        mp.delenv("HF_HUB_OFFLINE", raising=False)
        mp.setenv("NO_PROXY", "127.0.0.1,localhost")  # a proxy from the environment must not see loopback calls
        mp.setenv("no_proxy", "127.0.0.1,localhost")
        mp.delenv("HUGGING_FACE_HUB_TOKEN", raising=False)
        # huggingface_hub reads these at import time: point them here too, as if HF_ENDPOINT had been set
        # before the import (1.33 fetches an agent-harness registry from constants.ENDPOINT, not from the
        # HfApi's endpoint; and hf_hub_url swaps in `endpoint` only where the template starts with
        # constants.ENDPOINT, so the two must change together)
        mp.setattr(constants, "ENDPOINT", server.url)
        mp.setattr(constants, "HUGGINGFACE_CO_URL_TEMPLATE", server.url + "/{repo_id}/resolve/{revision}/{filename}")
        mp.setattr(constants, "HF_HUB_OFFLINE", False)
        mp.setattr(constants, "HF_TOKEN_PATH", str(hf_home / "token"))
        isolate_hf_caches(mp, hf_home)
        yield server
        assert blocked == [], f"something tried to reach the network: {blocked}"
        unexpected = [r for r in server.state.unhandled if r[1] != "/api/agent-harnesses"]
        assert unexpected == [], f"the client called routes the loopback hub does not know: {unexpected}"


@pytest.fixture(autouse=True)
def _isolated(hub, tmp_path, monkeypatch):
    monkeypatch.setenv("VT_HOME", str(tmp_path / "vt-home"))
    monkeypatch.setenv("HF_ENDPOINT", hub.url)


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _card(path: Path, **extra) -> str:
    from vtdata.cards import render_dataset_card

    return render_dataset_card(path, extra)


# --- push / pull ------------------------------------------------------------------------------------
def test_push_then_pull_gives_identical_bytes_and_a_commit_sha(hub, tiny, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vtdata.hub import pull_dataset, push_dataset
    from vtdata.store import content_hash

    card = _card(tiny, repo_id="me/tiny", version="v1")
    pushed = push_dataset(tiny, "me/tiny", "v1", card)
    assert pushed["repo_id"] == "me/tiny" and pushed["version"] == "v1"
    assert SHA.fullmatch(pushed["commit"])
    repo = hub.repo("me/tiny")
    assert repo.tags == {"v1": pushed["commit"]}
    assert repo.branches["main"] == pushed["commit"]
    commits_after_push = len(repo.commits)
    assert commits_after_push == 2  # the repo's initial commit + exactly one commit for the version

    path, sha = pull_dataset("me/tiny", "v1")
    assert sha == pushed["commit"]
    pulled = _files(path)
    source = _files(tiny)
    assert {k: v for k, v in pulled.items() if k not in ("README.md", ".gitattributes")} == source
    assert pulled["README.md"].decode() == card

    copy, copy_sha = pull_dataset("me/tiny", "v1", tmp_path / "copy")
    assert copy_sha == sha and copy == (tmp_path / "copy").resolve()
    assert not (copy / ".gitattributes").exists()
    assert {k: v for k, v in _files(copy).items() if k != "README.md"} == source
    by_sha, same = pull_dataset("me/tiny", sha, tmp_path / "by-sha")
    assert same == sha and content_hash(by_sha) == content_hash(copy)

    dataset = LeRobotDataset("me/tiny", root=copy)
    assert len(dataset) == EPISODES * FRAMES and dataset.num_episodes == EPISODES


def test_pushing_an_existing_tag_fails_and_changes_nothing(hub, tiny, other):
    from vtdata.hub import push_dataset
    from vtdata.store import VersionExistsError

    first = push_dataset(tiny, "me/immutable", "v1", _card(tiny))
    repo = hub.repo("me/immutable")
    commits = dict(repo.commits)
    with pytest.raises(VersionExistsError) as info:
        push_dataset(other, "me/immutable", "v1", _card(other))
    assert "hf:me/immutable@v1" in str(info.value) and "immutable" in str(info.value)
    assert repo.tags == {"v1": first["commit"]}
    assert repo.commits == commits and repo.branches["main"] == first["commit"]


def test_pulling_a_missing_revision_lists_the_tags(hub, tiny, other):
    from vtdata.hub import pull_dataset, push_dataset
    from vtdata.store import VersionNotFoundError

    push_dataset(tiny, "me/versions", "v1", _card(tiny))
    push_dataset(other, "me/versions", "v2", _card(other))
    with pytest.raises(VersionNotFoundError) as info:
        pull_dataset("me/versions", "v9")
    message = str(info.value)
    assert "v9" in message and "tags of me/versions: v1, v2" in message
    with pytest.raises(VersionNotFoundError, match="no dataset repo me/nothing"):
        pull_dataset("me/nothing", "v1")


def test_each_tag_is_exactly_its_dataset(hub, tiny, tmp_path):
    """Files of an earlier version that the new one lacks are deleted in the version's commit."""
    from vtdata.hub import pull_dataset, push_dataset

    extended = shutil.copytree(tiny, tmp_path / "extended")
    (extended / "notes.txt").write_text("only in va")
    va = push_dataset(extended, "me/snapshots", "va", _card(extended))
    vb = push_dataset(tiny, "me/snapshots", "vb", _card(tiny))
    assert vb["deleted"] == 1
    path_a, sha_a = pull_dataset("me/snapshots", "va")
    path_b, sha_b = pull_dataset("me/snapshots", "vb")
    assert (sha_a, sha_b) == (va["commit"], vb["commit"])
    assert (path_a / "notes.txt").read_text() == "only in va"
    assert not (path_b / "notes.txt").exists()


# preupload goes through http_backoff, which retries 5xx: fail it with a 400 (not retried)
@pytest.mark.parametrize("route, status", [("commit", 500), ("preupload", 400), ("create_tag", 500)])
def test_a_failed_push_leaves_no_version(hub, tiny, route, status):
    from vtdata.hub import HubError, list_tags, pull_dataset, push_dataset
    from vtdata.store import VersionNotFoundError

    repo_id = f"me/failing-{route.replace('_', '-')}"
    hub.fail_next(route, status)
    with pytest.raises(HubError):
        push_dataset(tiny, repo_id, "v1", _card(tiny))
    assert list_tags(repo_id) == {}
    with pytest.raises(VersionNotFoundError):
        pull_dataset(repo_id, "v1")
    retried = push_dataset(tiny, repo_id, "v1", _card(tiny))  # nothing stands in the way of a retry
    assert list_tags(repo_id) == {"v1": retried["commit"]}


def test_an_unreachable_hub_is_a_clear_error(hub, tiny, monkeypatch):
    from vtdata.hub import HubUnreachableError, pull_dataset, push_dataset

    with socket.socket() as probe:  # a loopback port with nothing listening
        probe.bind(("127.0.0.1", 0))
        closed = f"http://127.0.0.1:{probe.getsockname()[1]}"
    monkeypatch.setenv("HF_ENDPOINT", closed)
    with pytest.raises(HubUnreachableError) as info:
        pull_dataset("me/never-pulled", "v1")
    message = str(info.value)
    assert closed in message and "HF_ENDPOINT" in message and "HF_TOKEN" in message
    assert "only when asked" in message
    with pytest.raises(HubUnreachableError):
        push_dataset(tiny, "me/never-pushed", "v1", _card(tiny))

    monkeypatch.setenv("HF_ENDPOINT", hub.url)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(HubUnreachableError, match="HF_HUB_OFFLINE"):
        pull_dataset("me/never-pulled", "v1")


def test_bad_repo_or_version_is_a_value_error(tiny):
    from vtdata.hub import pull_dataset, push_dataset

    with pytest.raises(ValueError, match="hf:OWNER/NAME@REVISION"):
        push_dataset(tiny, "no-owner", "v1", "card")
    with pytest.raises(ValueError, match="hf:OWNER/NAME@REVISION"):
        pull_dataset("me/tiny", "v 1")


# --- the dataset card ------------------------------------------------------------------------------
def test_card_has_front_matter_schema_labels_stats_and_citation(tiny):
    card = _card(tiny, repo_id="me/tiny", version="v1")
    assert card.startswith("---\n")
    front = yaml.safe_load(card.split("---\n")[1])
    assert front["task_categories"] == ["robotics"]
    assert {"LeRobot", "vt", "vision-and-touch"} <= set(front["tags"])
    assert front["license"] == "mit"

    # declared dtype and shape, then what a stock LeRobotDataset item holds (a shape-(1,) feature: a scalar)
    assert "| `observation.state` | float32 | (3,) | float32 (3,) | x, y, z | end-effector position (m) |" in card
    assert "| `action` | float32 | (3,) | float32 (3,) | dx, dy, dz |" in card
    assert "| `observation.ft_window` | float32 | (32, 6) | float32 (32, 6) | time, wrench |" in card
    assert "| `frame_index` | int64 | (1,) | int64 () |" in card
    assert "## Training stock LeRobot policies" not in card  # not a vt collection

    assert "## Labels" in card and "### Config" in card and "threshold_N: 2.0" in card
    assert "`0123abc`" in card  # code version
    assert "## Statistics" in card and "| `observation.ft_window` | 8 |" in card
    assert "insert the square peg" in card and "hf:me/tiny@v1" in card

    assert "@inproceedings{lee2019making" in card
    assert ("Making Sense of Vision and Touch: Self-Supervised Learning of Multimodal Representations for "
            "Contact-Rich Tasks") in card
    for author in ("Lee, Michelle A.", "Zhu, Yuke", "Srinivasan, Krishnan", "Shah, Parth", "Savarese, Silvio",
                   "Fei-Fei, Li", "Garg, Animesh", "Bohg, Jeannette"):
        assert author in card
    assert "ICRA" in card and "2019" in card


def test_card_without_vt_labels_or_stats(other, tmp_path):
    bare = shutil.copytree(other, tmp_path / "bare")
    (bare / "meta" / "stats.json").unlink()
    card = _card(bare, license="cc-by-4.0", tags=["peg-insertion"])
    front = yaml.safe_load(card.split("---\n")[1])
    assert front["license"] == "cc-by-4.0" and "peg-insertion" in front["tags"]
    assert "no label metadata" in card and "No `meta/stats.json`" in card
    assert "CC BY 4.0" in card


def test_card_template_ships_relative_to_the_repository():
    from vtdata import cards

    assert cards.CARDS_DIR == Path(cards.__file__).resolve().parents[1] / "cards"
    assert (cards.CARDS_DIR / cards.DATASET_TEMPLATE).is_file()


# --- the CLI against the loopback Hub ---------------------------------------------------------------
def test_cli_push_and_pull_through_the_hub(hub, tiny, tmp_path, capsys):
    pushed = run_cli(["push", str(tiny), "hf:me/cli@v1", "--json", "--quiet"])
    out = capsys.readouterr().out
    assert pushed["target"] == "hub" and SHA.fullmatch(pushed["immutable_id"])
    assert pushed["immutable_id"] in out and "tagged v1" in out
    readme = hub.repo("me/cli").commits[pushed["commit"]].files["README.md"].decode()
    assert "hf:me/cli@v1" in readme and "## Schema" in readme

    pulled = run_cli(["pull", "hf:me/cli@v1", "--to", str(tmp_path / "cli-copy"), "--quiet"])
    out = capsys.readouterr().out
    assert pulled["immutable_id"] == pushed["commit"] and pulled["target"] == "hub"
    assert pulled["total_frames"] == EPISODES * FRAMES
    assert str(tmp_path / "cli-copy") in out and pushed["commit"] in out
    assert json.loads((tmp_path / "cli-copy" / "meta" / "info.json").read_text())["vt"] == VT_INFO

    with pytest.raises(ValueError, match="exists already"):
        run_cli(["push", str(tiny), "hf:me/cli@v1"])
    with pytest.raises(ValueError, match="tags of me/cli: v1"):
        run_cli(["pull", "hf:me/cli@v2"])


# --- large files: the path huggingface_hub takes for parquet, mp4 and weights ------------------------------
@pytest.fixture(scope="module")
def real_dataset(tmp_path_factory) -> Path:
    from vtdata.collect import CollectConfig, collect

    out = tmp_path_factory.mktemp("real") / "pegs"
    collect(CollectConfig(policy="mixed", pegs=("square", "round"), episodes=2, seed=0, max_steps=15, image_size=32),
            out)
    return out


@pytest.fixture(scope="module")
def real_model(real_dataset, tmp_path_factory) -> Path:
    from vtmodels.model import ModelConfig
    from vtmodels.train import TrainConfig, train

    out = tmp_path_factory.mktemp("real-model") / "repr"
    train(real_dataset, out, TrainConfig(model=ModelConfig(z_dim=16, image_size=32), epochs=1, batch_size=8,
                                         val_fraction=0.5), progress=False)
    return out


def _requests_since(hub, start: int) -> list[tuple[str, str]]:
    with hub.state.lock:
        return list(hub.state.requests[start:])


def _large(commit, suffixes) -> dict:
    from hub_server import LfsFile

    return {p: b for p, b in commit.files.items() if p.endswith(suffixes) and isinstance(b, LfsFile)}


def test_a_real_dataset_and_model_go_through_xet_both_ways(hub, real_dataset, real_model, tmp_path):
    """With hf_xet installed, huggingface_hub sends every large file through Xet, whatever the server: upload
    grants and xorbs, a shard naming each file's chunks, lfsFile pointers in the commit; a pull asks for each
    file's reconstruction and fetches the xorb ranges. The loopback Hub rebuilds each file from its xorbs and
    checks its sha256, so what arrives is the data itself."""
    import hashlib

    from huggingface_hub.utils._runtime import is_xet_available
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vtdata.hub import pull_dataset, pull_model, push_dataset, push_model

    assert is_xet_available()  # a dependency of huggingface_hub 1.x on this platform: the path the Hub sees
    for kind, src, repo_type, suffixes in (("dataset", real_dataset, "dataset", (".parquet", ".mp4")),
                                           ("model", real_model, "model", (".safetensors", ".pt"))):
        start = len(hub.state.requests)
        if kind == "dataset":
            pushed = push_dataset(src, f"me/real-{kind}", "v1", _card(src))
        else:
            pushed = push_model(src, f"me/real-{kind}", "v1")
        routes = [path for _, path in _requests_since(hub, start)]
        commit = hub.repo(f"me/real-{kind}", repo_type=repo_type).commits[pushed["commit"]]
        large = _large(commit, suffixes)
        # what a user sees: a training folder's own bookkeeping (.checkpoint/, .vt-lock) is not pushed
        local = {p.relative_to(src).as_posix(): p for p in src.rglob("*")
                 if p.is_file() and not any(part.startswith(".") for part in p.relative_to(src).parts)}
        expected = {rel for rel in local if rel.endswith(suffixes)}
        assert set(large) == expected and expected, (kind, sorted(large), sorted(expected))
        for rel, blob in large.items():  # a pointer to exactly the local bytes, rebuilt from Xet chunks
            data = local[rel].read_bytes()
            assert blob.sha256 == hashlib.sha256(data).hexdigest() and blob.size == len(data) and blob.xet_hash
            assert hub.state.objects[blob.sha256] == data
        assert isinstance(commit.files["README.md"], bytes)  # text stays a regular file
        every_large = _large(commit, ("",))  # the figures (.png) are binary: large files too
        assert any("/xet-write-token/" in r for r in routes)
        assert any(r.startswith("/cas/v1/xorb-grants/") for r in routes)
        assert any(r.startswith("/cas/v1/xorb-commits/") for r in routes)
        assert any(r in ("/cas/v2/shards", "/cas/v1/shards") for r in routes)
        assert not any(r.endswith("/info/lfs/objects/batch") for r in routes)  # not the older LFS path

        start = len(hub.state.requests)
        pull = pull_dataset if kind == "dataset" else pull_model
        copy, sha = pull(f"me/real-{kind}", "v1", tmp_path / f"{kind}-copy")
        assert sha == pushed["commit"]
        routes = [path for _, path in _requests_since(hub, start)]
        assert any("/xet-read-token/" in r for r in routes)
        assert sum(r.startswith(("/cas/v2/reconstructions/", "/cas/v1/reconstructions/")) for r in routes) \
            == len(every_large)
        assert any(r.startswith("/cas/fetch/") for r in routes)
        for rel, path in local.items():
            assert (copy / rel).read_bytes() == path.read_bytes(), rel
    stock = LeRobotDataset("me/real-dataset", root=tmp_path / "dataset-copy")
    assert stock.num_episodes == 2 and tuple(stock[0]["observation.depth"].shape) == (32, 32, 1)


def test_without_hf_xet_large_files_take_the_lfs_batch_path(hub, tmp_path, monkeypatch):
    """huggingface_hub without hf_xet (or with HF_HUB_DISABLE_XET=1) uses git LFS: the batch API, a PUT of each
    object and its verify, the same lfsFile pointers; downloads come from resolve."""
    from huggingface_hub import constants

    from vtdata.collect import CollectConfig, collect
    from vtdata.hub import pull_dataset, push_dataset

    real_dataset = tmp_path / "pegs"  # its own content: the Hub stores an object once, whichever path brought it
    collect(CollectConfig(policy="random", episodes=1, seed=5, max_steps=10, image_size=16), real_dataset)
    monkeypatch.setattr(constants, "HF_HUB_DISABLE_XET", True)
    start = len(hub.state.requests)
    pushed = push_dataset(real_dataset, "me/real-lfs", "v1", _card(real_dataset))
    routes = [path for _, path in _requests_since(hub, start)]
    assert "/datasets/me/real-lfs.git/info/lfs/objects/batch" in routes
    large = _large(hub.repo("me/real-lfs").commits[pushed["commit"]], (".parquet", ".mp4"))
    assert large and all(f"/lfs/objects/{b.sha256}" in routes and f"/lfs/verify/{b.sha256}" in routes
                         for b in large.values())
    assert not any(r.startswith("/cas/") for r in routes)
    copy, _ = pull_dataset("me/real-lfs", "v1", tmp_path / "copy")
    for path in real_dataset.rglob("*"):
        if path.is_file():
            assert (copy / path.relative_to(real_dataset)).read_bytes() == path.read_bytes()


def test_a_failed_large_file_upload_leaves_no_version_and_says_so(hub, real_dataset):
    from vtdata.hub import HubError, list_tags, push_dataset

    hub.fail_next("shard", 400)  # the CAS refuses the shard that registers the files: not retried
    with pytest.raises(HubError, match=r"large-file \(Xet\) transfer failed"):
        push_dataset(real_dataset, "me/real-failing", "v1", _card(real_dataset))
    assert list_tags("me/real-failing") == {}


def test_card_of_a_vt_dataset_states_what_loads_and_how_stock_policies_train(real_dataset):
    """The schema as a stock load returns it (checked against a stock load in test_lerobot_stock), the camera
    and the depth array, and the stock training commands."""
    card = _card(real_dataset, repo_id="me/pegs", version="v1")
    assert "| `observation.images.front` | video | (32, 32, 3) | float32 (3, 32, 32) in [0, 1] |" in card
    assert "| `observation.depth` | float32 | (32, 32, 1) | float32 (32, 32, 1) |" in card
    assert "| `label.flow_mask` | bool | (32, 32, 1) | bool (32, 32, 1) |" in card
    assert "| `truth.outcome` | int64 | (1,) | int64 () |" in card
    assert "## Training stock LeRobot policies on it" in card
    assert ("lerobot-train --policy.type=act --dataset.repo_id=me/pegs --dataset.root=DIR "
            "--policy.push_to_hub=false") in card
    assert "as recorded in `meta/vt.json`" in card and "### Camera" in card
