"""Collection end to end: determinism across workers, crash safety, stock LeRobot loading."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from vtdata import schema
from vtdata.cell.reward import OUTCOME_LABELS
from vtdata.collect import CollectConfig, collect, finished_shards, simulate_episode, work_dir
from vtdata.labels import AlignmentParams, photometric_error
from vtdata.merge import DatasetError, merge_datasets

# As `vt collect --seed 3` makes it: the partner draws use the collection seed.
CONFIG = CollectConfig(policy="mixed", pegs=("square", "triangle"), episodes=4, seed=3, max_steps=15,
                       image_size=32, alignment=AlignmentParams(seed=3))


def _tables(root: Path):
    return [pq.read_table(f) for f in sorted((root / "data").rglob("*.parquet"))]


def _episodes(root: Path):
    return pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")


def _load(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("vt/test", root=root, video_backend="pyav")


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    base = tmp_path_factory.mktemp("collect")
    one = base / "one"
    summary = collect(CONFIG, one, workers=1)
    return one, summary


@pytest.fixture(scope="module")
def collected_two_workers(tmp_path_factory):
    # One publish, at the end: with progress publishes every 10 s, a slower (busier) machine would also do
    # more merges, so the time this takes would grow faster than the machine slows down.
    out = tmp_path_factory.mktemp("collect2") / "two"
    collect(CONFIG, out, workers=2, publish_every=3600)
    return out


def test_summary_and_layout(collected):
    root, summary = collected
    assert summary["episodes"] == 4
    assert summary["frames"] == sum(t.num_rows for t in _tables(root))
    assert sum(summary["outcomes"].values()) == 4
    assert not work_dir(root).exists()  # the staging area is gone once the dataset is final
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20
    assert "vt" not in info  # lerobot warns about unknown fields of info.json: vt's block is meta/vt.json
    vt = json.loads((root / "meta" / "vt.json").read_text())
    assert vt["config"]["seed"] == 3
    assert vt["labels"]["alignment"]["max_shift"] == 10
    assert len(vt["camera"]["intrinsics"]) == 3
    assert set(schema.features(32)) <= set(info["features"])


def test_stock_lerobot_loads_every_feature(collected):
    root, summary = collected
    ds = _load(root)
    assert len(ds) == summary["frames"] and ds.num_episodes == 4
    item = ds[3]
    assert tuple(item[schema.RGB].shape) == (3, 32, 32)
    assert tuple(item[schema.DEPTH].shape) == (32, 32, 1)
    assert tuple(item[schema.FORCE_TORQUE].shape) == (32, 6)
    assert tuple(item[schema.FLOW].shape) == (32, 32, 2)
    assert item["task"] == schema.task_sentence("square")
    assert ds[summary["frames"] - 1]["task"] == schema.task_sentence("triangle")


def test_same_dataset_whatever_the_number_of_workers(collected, collected_two_workers):
    one, _ = collected
    two = collected_two_workers
    for a, b in zip(_tables(one), _tables(two), strict=True):
        assert a.equals(b)
    assert _episodes(one).equals(_episodes(two))
    assert (one / "meta" / "stats.json").read_text() == (two / "meta" / "stats.json").read_text()
    # lerobot aggregates stats over a set: in another process (hash seed) the order would differ, and
    # with it the content hash of an identical dataset; the keys are written sorted.
    keys = list(json.loads((one / "meta" / "stats.json").read_text()))
    assert keys == sorted(keys)
    da, db = _load(one), _load(two)
    for i in range(len(da)):
        for key in (schema.RGB, schema.DEPTH):
            assert np.array_equal(da[i][key].numpy(), db[i][key].numpy()), (i, key)


def test_partners_are_inside_their_episode_and_shifted_within_range(collected):
    root, _ = collected
    for table in _tables(root):
        index = table.column("index").to_numpy()
        partner = table.column(schema.PARTNER).to_numpy()
        shift = table.column(schema.PARTNER_SHIFT).to_numpy()
        ok = partner >= 0
        assert ok.mean() > 0.7
        assert np.all(partner[ok] == index[ok] + shift[ok])
        assert np.all((2 <= np.abs(shift[ok])) & (np.abs(shift[ok]) <= 10))
        assert np.all((partner[ok] >= index[0]) & (partner[ok] <= index[-1]))


def test_flow_explains_the_next_frame_better_than_zero_flow():
    # At 128 px a 1 cm step moves the arm by about a pixel; warp frame t+1 back by the flow.
    config = CollectConfig(policy="heuristic", pegs=("round",), episodes=1, seed=1, max_steps=12)
    frames, _ = simulate_episode(config, 0)
    rgb, flow, mask = frames[schema.RGB], frames[schema.FLOW], frames[schema.FLOW_MASK][..., 0].astype(bool)
    better, checked = 0, 0
    for t in range(len(rgb) - 1):
        moving = mask[t] & (np.linalg.norm(flow[t], axis=-1) > 0.5)
        if moving.sum() < 20:
            continue
        img0, img1 = rgb[t].astype(np.float32), rgb[t + 1].astype(np.float32)
        checked += 1
        better += photometric_error(img0, img1, flow[t], moving) < 0.7 * photometric_error(
            img0, img1, np.zeros_like(flow[t]), moving)
    assert checked >= 5
    assert better / checked >= 0.8


def test_existing_output_is_never_overwritten(collected, tmp_path):
    root, _ = collected
    before = (root / "meta" / "info.json").read_bytes()
    with pytest.raises(ValueError, match="exists and holds a finished dataset"):
        collect(CONFIG, root)
    assert (root / "meta" / "info.json").read_bytes() == before


def test_resume_of_a_finished_collection_does_nothing(collected):
    root, summary = collected
    result = collect(CONFIG, root, resume=True)
    assert result["simulated"] == 0 and result["frames"] == summary["frames"]


def test_shards_from_two_machines_merge_into_the_single_run(collected, tmp_path):
    first = CollectConfig(**{**CONFIG.__dict__, "episodes": 2})
    second = CollectConfig(**{**CONFIG.__dict__, "episodes": 2, "first_episode": 2})
    collect(first, tmp_path / "a")
    collect(second, tmp_path / "b")
    merge_datasets([tmp_path / "a", tmp_path / "b"], tmp_path / "ab", contact=CONFIG.contact,
                   alignment=CONFIG.alignment)
    for a, b in zip(_tables(collected[0]), _tables(tmp_path / "ab"), strict=True):
        assert a.equals(b)
    with pytest.raises(DatasetError, match="exists"):
        merge_datasets([tmp_path / "a"], tmp_path / "ab")


def _spawn_collect(out: Path, resume: bool, stop_after: int | None = None) -> subprocess.Popen:
    """`vt collect` of CONFIG in its own process; with stop_after=K it stops once it has written K shards
    (vtdata.files.pause_point), and says so in out's sibling file .pause."""
    args = [sys.executable, "-m", "pipelines.cli", "collect", "--policy", CONFIG.policy, "--peg",
            ",".join(CONFIG.pegs), "--episodes", str(CONFIG.episodes), "--seed", str(CONFIG.seed),
            "--max-steps", str(CONFIG.max_steps), "--image-size", str(CONFIG.image_size), "--out", str(out),
            "--publish-every", "0", "--quiet"]
    env = dict(os.environ)
    if stop_after is not None:
        env.update(VT_PAUSE_AT=f"collect.shard-written#{stop_after}", VT_PAUSE_FILE=str(out.parent / ".pause"))
    return subprocess.Popen(args + (["--resume"] if resume else []), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env)


def _kill_when_stopped(proc: subprocess.Popen, out: Path) -> None:
    """Kill -9 the collection once it has stopped at its pause point: the event, not a timer, decides."""
    report = out.parent / ".pause"
    while not report.exists():
        assert proc.poll() is None, "collection ended before it could be killed"
        time.sleep(0.05)
    report.unlink()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def test_kill_9_keeps_a_loadable_dataset_and_resume_completes_it(collected, tmp_path):
    out = tmp_path / "killed"
    work = work_dir(out)
    for resume, stop_after, written in ((False, 1, 1), (True, 2, 3)):  # killed with 1, then 3 shards written
        _kill_when_stopped(_spawn_collect(out, resume, stop_after), out)
        shards = finished_shards(work)
        assert len(shards) == written
        if out.exists():  # what was published loads, and holds only finished episodes
            ds = _load(out)
            assert 1 <= ds.num_episodes <= len(shards)
    with pytest.raises(ValueError, match="pass --resume"):
        collect(CONFIG, out)
    assert _spawn_collect(out, resume=True).wait() == 0  # (pytest-timeout is the safety limit)
    for a, b in zip(_tables(collected[0]), _tables(out), strict=True):
        assert a.equals(b)
    assert not work.exists()


def test_resume_with_another_config_names_the_difference(tmp_path):
    out = tmp_path / "x"
    work_dir(out).mkdir(parents=True)
    (work_dir(out) / "config.json").write_text(json.dumps(CONFIG.to_dict()))
    other = CollectConfig(**{**CONFIG.__dict__, "max_steps": 16})
    with pytest.raises(ValueError, match="these differ: max_steps"):
        collect(other, out, resume=True)


def test_push_to_the_store_and_pull_back_identically(collected, tmp_path, monkeypatch):
    from vtdata.store import LocalStore, content_hash, parse_ref

    root, summary = collected
    monkeypatch.setenv("VT_HOME", str(tmp_path / "home"))
    store = LocalStore()
    manifest = store.publish(root, "pegs", "v1")
    assert manifest["content_hash"] == content_hash(root)
    path, immutable_id = store.resolve(parse_ref("pegs@v1"))
    pulled, pulled_hash = store.pull(parse_ref("pegs@v1"), tmp_path / "pulled")
    assert pulled_hash == immutable_id == content_hash(pulled) == content_hash(root)
    ds = _load(pulled)
    assert len(ds) == summary["frames"]
    with pytest.raises(ValueError, match="immutable"):
        store.publish(root, "pegs", "v1")


def test_relabel_with_min_distance_gives_far_partners(collected, tmp_path):
    """`vt label --min-distance-mm`: every partner's end effector is that far from its frame's."""
    from vtdata.merge import merge_datasets

    root, _ = collected
    out = tmp_path / "far"
    merge_datasets([root], out, alignment=AlignmentParams(min_shift=1, max_shift=4, seed=3, min_distance_mm=5.0))
    tables = _tables(out)
    index = np.concatenate([t.column("index").to_numpy() for t in tables])
    episode = np.concatenate([t.column("episode_index").to_numpy() for t in tables])
    state = np.concatenate([np.stack(t.column(schema.STATE).to_numpy(zero_copy_only=False)) for t in tables])
    partner = np.concatenate([t.column(schema.PARTNER).to_numpy() for t in tables])
    tip = dict(zip(index.tolist(), state[:, :3]))
    ep_of = dict(zip(index.tolist(), episode.tolist()))
    ok = partner >= 0
    assert ok.mean() > 0.3
    for i, p in zip(index[ok].tolist(), partner[ok].tolist()):
        assert ep_of[p] == ep_of[i]
        assert np.linalg.norm(tip[p] - tip[i]) >= 0.005 - 1e-9


def test_outcome_counts_in_the_data_equal_what_collection_reported(tmp_path):
    """truth.outcome at each episode's last frame is the episode's outcome, "completed" included (an episode
    that completes ends on that step: recorded before the step, "completed" never appeared)."""
    from vtdata.inspect import inspect_dataset

    config = CollectConfig(policy="mixed", pegs=("square", "round"), episodes=3, seed=0, max_steps=150,
                           image_size=16, heuristic_share=0.7)
    summary = collect(config, tmp_path / "ds")
    assert summary["outcomes"]["completed"] >= 1  # else the test shows nothing
    last = []
    for table in _tables(tmp_path / "ds"):
        episode = table.column("episode_index").to_numpy()
        outcome = table.column(schema.TRUTH_OUTCOME).to_numpy()
        success = table.column(schema.SUCCESS).to_numpy()
        for e in np.unique(episode):
            rows = episode == e
            last.append(OUTCOME_LABELS[outcome[rows][-1]])
            assert success[rows].any() == (last[-1] == "completed")
    assert {o: last.count(o) for o in summary["outcomes"]} == summary["outcomes"]
    inspected = inspect_dataset(tmp_path / "ds", tmp_path / "inspect")
    assert {o: inspected["outcomes"][o] for o in summary["outcomes"]} == summary["outcomes"]


def test_the_episode_writer_writes_lerobots_shard(tmp_path):
    """write_shard (the whole episode at once) against write_shard_lerobot (lerobot's add_frame / save_episode):
    every file byte for byte the same, except the camera's mean and std in the episode's statistics, which
    lerobot accumulates in float32; ours equal the exact values of the frames lerobot samples."""
    import filecmp

    from lerobot.datasets.compute_stats import sample_indices

    from vtdata.collect import write_shard, write_shard_lerobot

    # random episodes run to max_steps: 130 frames, so the statistics sample 100 of them as lerobot does
    config = CollectConfig(policy="random", pegs=("square",), episodes=1, seed=2, max_steps=130, image_size=32)
    frames, summary = simulate_episode(config, 0)
    assert summary["frames"] == 130 and len(sample_indices(130)) == 100
    ours, ref = tmp_path / "ours", tmp_path / "ref"
    write_shard(frames, summary, config, ours)
    write_shard_lerobot(frames, summary, config, ref)
    files = sorted(str(p.relative_to(ref)) for p in ref.rglob("*") if p.is_file())
    assert files == sorted(str(p.relative_to(ours)) for p in ours.rglob("*") if p.is_file())
    assert any(f.endswith(".mp4") for f in files) and "data/chunk-000/file-000.parquet" in files
    episodes = "meta/episodes/chunk-000/file-000.parquet"
    differ = [f for f in files if not filecmp.cmp(ours / f, ref / f, shallow=False)]
    assert set(differ) <= {episodes, "meta/stats.json"}
    stats = {name: json.loads((root / "meta" / "stats.json").read_text()) for name, root in (("a", ours), ("b", ref))}
    assert stats["a"].keys() == stats["b"].keys()
    for key in stats["a"]:
        for stat in stats["a"][key]:
            if key == schema.RGB and stat in ("mean", "std"):
                continue
            assert stats["a"][key][stat] == stats["b"][key][stat], (key, stat)
    a, b = pq.read_table(ours / episodes), pq.read_table(ref / episodes)
    assert a.schema.equals(b.schema)
    camera = f"stats/{schema.RGB}/"
    assert [c for c in a.column_names if not a[c].equals(b[c])] == [c for c in (camera + "mean", camera + "std")
                                                                    if not a[c].equals(b[c])]
    sampled = frames[schema.RGB][sample_indices(summary["frames"])].astype(np.float64) / 255.0
    for stat, truth in (("mean", sampled.mean(axis=(0, 1, 2))), ("std", sampled.std(axis=(0, 1, 2)))):
        got = np.asarray(a[camera + stat].to_pylist()[0], dtype=np.float64).ravel()
        lerobots = np.asarray(b[camera + stat].to_pylist()[0], dtype=np.float64).ravel()
        np.testing.assert_allclose(got, truth, rtol=1e-6)
        np.testing.assert_allclose(lerobots, truth, rtol=2e-2)  # lerobot's float32 sums
        np.testing.assert_allclose(np.asarray(stats["a"][schema.RGB][stat], np.float64).ravel(), truth, rtol=1e-6)


def test_the_episode_writer_refuses_an_array_of_the_wrong_shape(tmp_path):
    from vtdata.collect import write_shard

    config = CollectConfig(policy="random", pegs=("square",), episodes=1, seed=0, max_steps=5, image_size=32)
    frames, summary = simulate_episode(config, 0)
    state = frames[schema.STATE]
    frames[schema.STATE] = state[:, :5]
    with pytest.raises(ValueError, match=r"observation.state has shape \(5, 5\), the schema says \(5, 13\)"):
        write_shard(frames, summary, config, tmp_path / "shard")
    frames[schema.STATE] = state.astype(np.float64)
    with pytest.raises(ValueError, match=r"observation.state is float64, the schema says float32"):
        write_shard(frames, summary, config, tmp_path / "shard")
    assert not (tmp_path / "shard").exists()


def test_a_merge_of_two_schemas_names_the_features_that_differ(collected, tmp_path):
    import shutil

    root, _ = collected
    other = tmp_path / "older"
    shutil.copytree(root, other)
    info_path = other / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"][schema.TRUTH_OUTCOME]["description"] = "outcome so far (before the step)"
    info_path.write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"differs from .* in features truth.outcome \(its description \(what it "
                                           r"means\)\); only datasets of one schema merge"):
        merge_datasets([root, other], tmp_path / "merged")
    assert not (tmp_path / "merged").exists()
