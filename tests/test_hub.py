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
    with pytest.MonkeyPatch.context() as mp, HubServer(lifetime_s=120) as server:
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

    assert "| `observation.state` | float32 | (3,) | x, y, z | end-effector position (m) |" in card
    assert "| `action` | float32 | (3,) | dx, dy, dz |" in card
    assert "| `observation.ft_window` | float32 | (32, 6) | time, wrench |" in card
    assert "| `frame_index` | int64 | (1,) |" in card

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
