"""Dataset references, content hashes, the local store and the local side of `vt push/pull/datasets`.

Fully offline: HF_HUB_OFFLINE is on, every non-loopback connection is refused, and VT_HOME / HF_HOME
point into temporary folders.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest

from hub_server import guard_network, isolate_hf_caches

FPS = 20
FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"],
                          "info": {"description": "end-effector position (m)"}},
    "action": {"dtype": "float32", "shape": (3,), "names": ["dx", "dy", "dz"]},
    "observation.ft_window": {"dtype": "float32", "shape": (32, 6), "names": ["time", "wrench"]},
}
EPISODES, FRAMES = 2, 4

VT_INFO = {
    "labels": {"contact": {"definition": "|F_z| > threshold", "threshold_N": 2.0}},
    "config": {"peg": "square", "clearance_mm": 2.0},
    "code_version": "0123abc",
    "seeds": [0, 1],
}


def build_dataset(root: Path, *, seed: int = 0, episodes: int = EPISODES, frames: int = FRAMES,
                  vt: dict | None = None, repo_id: str = "local/tiny") -> Path:
    """A tiny, real, finalized LeRobot v3.0 dataset (no videos)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset.create(repo_id=repo_id, fps=FPS, root=root, features=FEATURES, use_videos=False)
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        for _ in range(frames):
            dataset.add_frame({
                "observation.state": rng.standard_normal(3).astype(np.float32),
                "action": rng.standard_normal(3).astype(np.float32),
                "observation.ft_window": rng.standard_normal((32, 6)).astype(np.float32),
                "task": "insert the square peg",
            })
        dataset.save_episode()
    dataset.finalize()
    if vt is not None:
        info_path = root / "meta" / "info.json"
        info = json.loads(info_path.read_text())
        info["vt"] = vt
        info_path.write_text(json.dumps(info, indent=4))
    return root


@pytest.fixture(scope="module", autouse=True)
def offline(tmp_path_factory):
    """No network for anything in this module; the Hub client is in offline mode."""
    from huggingface_hub import constants

    with pytest.MonkeyPatch.context() as mp:
        blocked = guard_network(mp)
        hf_home = tmp_path_factory.mktemp("hf-home")
        mp.setenv("HF_HOME", str(hf_home))
        mp.setenv("HF_HUB_OFFLINE", "1")
        mp.setattr(constants, "HF_HUB_OFFLINE", True)
        isolate_hf_caches(mp, hf_home)
        yield blocked
    assert blocked == [], f"something tried to reach the network: {blocked}"


@pytest.fixture(autouse=True)
def vt_home(tmp_path, monkeypatch) -> Path:
    home = tmp_path / "vt-home"
    monkeypatch.setenv("VT_HOME", str(home))
    return home


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("src") / "tiny", vt=VT_INFO)


@pytest.fixture(scope="module")
def other(tmp_path_factory) -> Path:
    """A second dataset with different content."""
    return build_dataset(tmp_path_factory.mktemp("src") / "other", seed=7, episodes=1)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _file_bytes(root: Path) -> dict[str, bytes]:
    from vtdata.store import _dataset_files

    return {rel: path.read_bytes() for rel, path in _dataset_files(root)}


# --- references ------------------------------------------------------------------------------
@pytest.mark.parametrize("text, expected", [
    ("peg@v1", (None, "peg", "v1")),
    ("peg-insertion@v1.2", (None, "peg-insertion", "v1.2")),
    ("peg_insertion.sim@1.0.0", (None, "peg_insertion.sim", "1.0.0")),
    ("peg@2026-12-13", (None, "peg", "2026-12-13")),
    ("hf:my-org/peg-insertion@v1", ("my-org", "peg-insertion", "v1")),
    ("hf:me/peg@main", ("me", "peg", "main")),
    ("hf:me/peg@" + "a" * 40, ("me", "peg", "a" * 40)),
])
def test_parse_ref_accepts_both_forms(text, expected):
    from vtdata.store import parse_ref

    ref = parse_ref(text)
    assert (ref.owner, ref.name, ref.version) == expected
    assert str(ref) == text
    assert ref.is_hub == text.startswith("hf:")
    if ref.is_hub:
        assert ref.repo_id == f"{expected[0]}/{expected[1]}"


@pytest.mark.parametrize("text", [
    "", "peg", "peg@", "@v1", "me/peg@v1", "hf:peg@v1", "hf:me/peg", "hf:/peg@v1", "peg@v 1", "pe g@v1",
    "peg@../x", "peg@v1/x", "peg@v1.json", "peg@.hidden", ".peg@v1", "hf:me/peg@v1@v2", "s3:me/peg@v1",
])
def test_parse_ref_rejects_bad_text_and_shows_both_forms(text):
    from vtdata.store import parse_ref

    with pytest.raises(ValueError) as info:
        parse_ref(text)
    message = str(info.value)
    assert repr(text) in message
    assert "NAME@VERSION" in message and "hf:OWNER/NAME@REVISION" in message


# --- content hash -------------------------------------------------------------------------------
def test_content_hash_is_deterministic_and_skips_images_and_dotfiles(tiny, tmp_path):
    from vtdata.store import content_hash

    first = content_hash(tiny)
    assert first.startswith("sha256:") and len(first) == len("sha256:") + 64
    assert content_hash(tiny) == first

    copy = _copy(tiny, tmp_path / "copy")
    (copy / "images" / "observation.images.front").mkdir(parents=True)
    (copy / "images" / "observation.images.front" / "frame_000000.png").write_bytes(b"staging")
    (copy / ".cache").mkdir()
    (copy / ".cache" / "x").write_text("cache")
    (copy / "meta" / ".DS_Store").write_text("finder")
    os.utime(copy / "meta" / "info.json", (0, 0))
    assert content_hash(copy) == first

    data = copy / "data" / "chunk-000" / "file-000.parquet"
    blob = bytearray(data.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    data.write_bytes(bytes(blob))
    assert content_hash(copy) != first

    renamed = _copy(tiny, tmp_path / "renamed")
    (renamed / "meta" / "stats.json").rename(renamed / "meta" / "stats2.json")
    assert content_hash(renamed) != first


# --- checking datasets ------------------------------------------------------------------------------
def test_check_dataset_dir_accepts_a_finalized_dataset(tiny):
    from vtdata.store import check_dataset_dir

    info = check_dataset_dir(tiny)
    assert info["codebase_version"] == "v3.0"
    assert info["total_episodes"] == EPISODES and info["total_frames"] == EPISODES * FRAMES


def test_not_a_directory_and_no_info_json_are_rejected(tiny, tmp_path):
    from vtdata.store import NotALeRobotDatasetError, check_dataset_dir

    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    with pytest.raises(NotALeRobotDatasetError, match="is not a directory"):
        check_dataset_dir(a_file)
    with pytest.raises(NotALeRobotDatasetError, match="does not exist"):
        check_dataset_dir(tmp_path / "missing")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(NotALeRobotDatasetError, match=r"is not a LeRobot dataset: no meta/info\.json"):
        check_dataset_dir(empty)


def test_truncated_parquet_is_rejected_naming_the_file(tiny, tmp_path):
    from vtdata.store import LocalStore, NotALeRobotDatasetError, check_dataset_dir

    for rel in ("data/chunk-000/file-000.parquet", "meta/episodes/chunk-000/file-000.parquet"):
        broken = _copy(tiny, tmp_path / rel.replace("/", "_"))
        path = broken / rel
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
        with pytest.raises(NotALeRobotDatasetError) as info:
            check_dataset_dir(broken)
        assert rel in str(info.value) and "truncated" in str(info.value)
        store = LocalStore()
        with pytest.raises(NotALeRobotDatasetError, match=rel):
            store.publish(broken, "broken", "v1")
        assert store.list() == []


def test_missing_data_file_listed_in_episodes_is_rejected(tiny, tmp_path):
    from vtdata.store import NotALeRobotDatasetError, check_dataset_dir

    broken = _copy(tiny, tmp_path / "broken")
    (broken / "data" / "chunk-000" / "file-000.parquet").unlink()
    with pytest.raises(NotALeRobotDatasetError, match=r"data/chunk-000/file-000\.parquet"):
        check_dataset_dir(broken)


def test_wrong_codebase_version_is_rejected_naming_both(tiny, tmp_path):
    from vtdata.store import LocalStore, NotALeRobotDatasetError, check_dataset_dir

    old = _copy(tiny, tmp_path / "old")
    info_path = old / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["codebase_version"] = "v2.1"
    info_path.write_text(json.dumps(info))
    with pytest.raises(NotALeRobotDatasetError) as err:
        check_dataset_dir(old)
    assert "'v2.1'" in str(err.value) and "'v3.0'" in str(err.value)
    with pytest.raises(NotALeRobotDatasetError, match="v2.1"):
        LocalStore().publish(old, "old", "v1")


# --- the local store ----------------------------------------------------------------------------------
def test_publish_resolve_pull_keep_the_content_hash(tiny, tmp_path, vt_home):
    from vtdata.store import LocalStore, content_hash

    store = LocalStore()
    assert store.home == vt_home
    source_hash = content_hash(tiny)
    manifest = store.publish(tiny, "peg", "v1")
    assert manifest["content_hash"] == source_hash
    assert manifest["name"] == "peg" and manifest["version"] == "v1"
    assert manifest["codebase_version"] == "v3.0"
    assert (manifest["total_episodes"], manifest["total_frames"]) == (EPISODES, EPISODES * FRAMES)
    assert manifest["source"] == str(tiny.resolve())
    assert manifest["created"].endswith("Z")

    version_dir = vt_home / "datasets" / "peg" / "v1"
    on_disk = json.loads((vt_home / "datasets" / "peg" / "v1.json").read_text())
    assert on_disk["content_hash"] == source_hash
    assert not any(p.name.startswith(".tmp") for p in (vt_home / "datasets" / "peg").iterdir())

    path, immutable_id = store.resolve("peg@v1")
    assert path == version_dir and immutable_id == source_hash
    assert content_hash(path) == source_hash
    assert not os.stat(path / "meta" / "info.json").st_mode & stat.S_IWUSR  # stored files are read-only

    pulled, pulled_id = store.pull("peg@v1", tmp_path / "pulled")
    assert pulled_id == source_hash and content_hash(pulled) == source_hash
    assert _file_bytes(pulled) == _file_bytes(tiny)
    assert os.stat(pulled / "meta" / "info.json").st_mode & stat.S_IWUSR  # the copy is the user's

    assert [(m["name"], m["version"]) for m in store.list()] == [("peg", "v1")]
    assert store.verify("peg", "v1")["ok"] is True


def test_pulled_copy_loads_with_lerobot(tiny, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vtdata.store import LocalStore

    store = LocalStore()
    store.publish(tiny, "peg", "v1")
    pulled, _ = store.pull("peg@v1", tmp_path / "pulled")
    dataset = LeRobotDataset("local/tiny", root=pulled)
    assert len(dataset) == EPISODES * FRAMES
    assert dataset.num_episodes == EPISODES
    item = dataset[0]
    assert tuple(item["observation.ft_window"].shape) == (32, 6)
    assert item["task"] == "insert the square peg"


def test_publishing_an_existing_version_fails_and_keeps_the_first(tiny, other):
    from vtdata.store import LocalStore, VersionExistsError, content_hash

    store = LocalStore()
    first = store.publish(tiny, "peg", "v1")
    with pytest.raises(VersionExistsError) as info:
        store.publish(other, "peg", "v1")
    assert "peg@v1" in str(info.value) and "immutable" in str(info.value)
    assert isinstance(info.value, ValueError)
    path, immutable_id = store.resolve("peg@v1")
    assert immutable_id == first["content_hash"] == content_hash(path)
    assert store.verify("peg", "v1")["ok"]
    assert len(store.list()) == 1
    second = store.publish(other, "peg", "v2")  # a new version is fine
    assert second["content_hash"] == content_hash(other) != first["content_hash"]
    assert [m["version"] for m in store.list()] == ["v1", "v2"]


def test_a_failed_publish_leaves_no_version(tiny, monkeypatch, vt_home):
    from vtdata import store as store_module
    from vtdata.store import LocalStore, VersionNotFoundError

    real_fsync = os.fsync
    calls = {"n": 0}

    def flaky_fsync(fd):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError(28, "No space left on device (simulated)")
        return real_fsync(fd)

    monkeypatch.setattr(store_module.os, "fsync", flaky_fsync)
    store = LocalStore()
    with pytest.raises(OSError, match="simulated"):
        store.publish(tiny, "peg", "v1")
    monkeypatch.setattr(store_module.os, "fsync", real_fsync)

    assert store.list() == [] and store.versions("peg") == []
    leftovers = [p.name for p in (vt_home / "datasets" / "peg").iterdir() if p.name != ".lock"]
    assert leftovers == []
    with pytest.raises(VersionNotFoundError):
        store.resolve("peg@v1")
    assert store.publish(tiny, "peg", "v1")["version"] == "v1"  # and the version can still be published


def test_a_failed_manifest_write_rolls_the_version_back(tiny, monkeypatch, vt_home):
    from vtdata import store as store_module
    from vtdata.store import LocalStore

    def broken_write(path, data):
        raise OSError("disk full while writing the manifest (simulated)")

    monkeypatch.setattr(store_module, "_write_json_atomic", broken_write)
    store = LocalStore()
    with pytest.raises(OSError, match="simulated"):
        store.publish(tiny, "peg", "v1")
    assert not (vt_home / "datasets" / "peg" / "v1").exists()
    assert store.list() == []


def test_resolving_a_missing_version_lists_the_versions_that_exist(tiny, other):
    from vtdata.store import LocalStore, VersionNotFoundError

    store = LocalStore()
    with pytest.raises(VersionNotFoundError, match="the store is empty"):
        store.resolve("peg@v1")
    store.publish(tiny, "peg", "v1")
    store.publish(other, "peg", "v2")
    with pytest.raises(VersionNotFoundError) as info:
        store.resolve("peg@v3")
    assert "peg@v3" in str(info.value) and "v1, v2" in str(info.value)
    with pytest.raises(VersionNotFoundError, match="datasets in the store: peg"):
        store.resolve("cube@v1")
    with pytest.raises(ValueError, match="Hub reference"):
        store.resolve("hf:me/peg@v1")


def test_verify_detects_a_modified_copy(tiny):
    from vtdata.store import IntegrityError, LocalStore

    store = LocalStore()
    store.publish(tiny, "peg", "v1")
    path, _ = store.resolve("peg@v1")
    target = path / "meta" / "stats.json"
    os.chmod(target, 0o644)
    target.write_text(target.read_text().replace("0", "1", 1))
    with pytest.raises(IntegrityError, match="modified"):
        store.verify("peg", "v1")


def test_pull_refuses_a_non_empty_target(tiny, tmp_path):
    from vtdata.store import LocalStore

    store = LocalStore()
    store.publish(tiny, "peg", "v1")
    target = tmp_path / "busy"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    with pytest.raises(ValueError, match="not an empty folder"):
        store.pull("peg@v1", target)
    assert (target / "keep.txt").read_text() == "mine"


# --- the CLI (local store) -------------------------------------------------------------------------
def make_parser() -> argparse.ArgumentParser:
    """The shape of pipelines/cli.py's parser: a `common` parent with --json/--quiet, then register()."""
    from pipelines.datasets_cli import register

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true")
    common.add_argument("--quiet", action="store_true")
    parser = argparse.ArgumentParser(prog="vt")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    register(sub, common)
    return parser


def run_cli(argv: list[str]) -> dict:
    args = make_parser().parse_args(argv)
    result = args.func(args)
    json.dumps(result)  # the caller prints it as JSON
    return result


def test_cli_push_pull_datasets_against_the_local_store(tiny, tmp_path, capsys, vt_home):
    from vtdata.store import VersionExistsError, content_hash

    pushed = run_cli(["push", str(tiny), "peg@v1", "--json"])
    assert pushed["command"] == "push" and pushed["target"] == "local"
    assert pushed["immutable_id"] == content_hash(tiny)
    assert "published peg@v1" in capsys.readouterr().out

    listed = run_cli(["datasets", "--verify"])
    out = capsys.readouterr().out
    assert [(d["name"], d["version"]) for d in listed["datasets"]] == [("peg", "v1")]
    assert listed["all_verified"] is True and listed["home"] == str(vt_home)
    assert "peg@v1" in out and content_hash(tiny).removeprefix("sha256:")[:12] in out

    in_place = run_cli(["pull", "peg@v1"])
    assert in_place["path"] == str(vt_home / "datasets" / "peg" / "v1")
    pulled = run_cli(["pull", "peg@v1", "--to", str(tmp_path / "out"), "--quiet"])
    out = capsys.readouterr().out
    assert pulled["immutable_id"] == content_hash(tiny) == content_hash(tmp_path / "out")
    assert pulled["total_frames"] == EPISODES * FRAMES
    assert str(tmp_path / "out") in out and content_hash(tiny) in out

    with pytest.raises(VersionExistsError):
        run_cli(["push", str(tiny), "peg@v1"])
    with pytest.raises(ValueError, match="NAME@VERSION"):
        run_cli(["push", str(tiny), "peg"])
    with pytest.raises(ValueError, match="peg@v9.*versions of peg: v1"):
        run_cli(["pull", "peg@v9"])
    with pytest.raises(ValueError, match="is not a LeRobot dataset"):
        run_cli(["push", str(tmp_path), "peg@v2"])


def test_cli_datasets_on_an_empty_store(capsys):
    result = run_cli(["datasets"])
    assert result["datasets"] == []
    assert "no datasets in the local store" in capsys.readouterr().out


def test_cli_help_explains_both_reference_forms(capsys):
    for command in ("push", "pull", "datasets"):
        with pytest.raises(SystemExit) as info:
            make_parser().parse_args([command, "--help"])
        assert info.value.code == 0
        text = capsys.readouterr().out
        assert "--json" in text
        if command != "datasets":
            assert "NAME@VERSION" in text and "hf:OWNER/NAME@REVISION" in text
