"""vtdata.loader (training samples straight from the v3.0 files) against stock LeRobotDataset, and bench_load."""

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from vtdata import schema
from vtdata.loader import SAMPLE_KEYS, EpisodeBatchSampler, EpisodeBlockSampler, TrainingSamples, episode_split


@pytest.fixture(scope="module")
def hf_cache(tmp_path_factory):
    """Stock loading copies the data into HF datasets' Arrow cache: keep that copy in a temporary folder."""
    import datasets.config

    saved = datasets.config.HF_DATASETS_CACHE
    datasets.config.HF_DATASETS_CACHE = tmp_path_factory.mktemp("hf-datasets-cache")
    yield
    datasets.config.HF_DATASETS_CACHE = saved


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from vtdata.collect import CollectConfig, collect
    from vtdata.labels import AlignmentParams

    out = tmp_path_factory.mktemp("loader") / "ds"
    collect(CollectConfig(policy="mixed", pegs=("square", "round"), episodes=4, seed=0, max_steps=20, image_size=32,
                          alignment=AlignmentParams(seed=0)), out, workers=1)
    return out


@pytest.fixture(scope="module")
def stock(dataset, hf_cache):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("vt/x", root=dataset, video_backend="pyav")


@pytest.fixture(scope="module")
def samples(dataset):
    return TrainingSamples(dataset, image_size=32)


@pytest.fixture(scope="module")
def all_samples(samples):
    return [samples[i] for i in range(len(samples))]


@pytest.fixture(scope="module")
def stock_items(stock):
    return [stock[i] for i in range(len(stock))]


def test_samples_equal_stock(samples, all_samples, stock_items):
    assert len(samples) == len(stock_items) == 80
    for i, (ours, item) in enumerate(zip(all_samples, stock_items)):
        assert set(ours) == set(SAMPLE_KEYS)
        assert ours["rgb"].shape == (3, 32, 32) and ours["rgb"].dtype == torch.float32
        assert (ours["rgb"] - item[schema.RGB]).abs().max() <= 1 / 255 + 1e-7
        assert ours["depth"].shape == (1, 32, 32) and ours["depth"].dtype == torch.float32
        assert torch.equal(ours["depth"], item[schema.DEPTH].permute(2, 0, 1))  # metres, exact
        assert torch.equal(ours["ft"], item[schema.FORCE_TORQUE]) and ours["ft"].shape == (32, 6)
        assert torch.equal(ours["proprio"], item[schema.STATE]) and ours["proprio"].shape == (13,)
        assert torch.equal(ours["action"], item[schema.ACTION])
        assert ours["flow"].shape == (2, 32, 32)
        assert torch.equal(ours["flow"], item[schema.FLOW].permute(2, 0, 1))
        assert ours["flow_mask"].shape == (1, 32, 32) and ours["flow_mask"].dtype == torch.float32
        assert torch.equal(ours["flow_mask"], item[schema.FLOW_MASK].permute(2, 0, 1).float())
        assert ours["contact_next"].shape == () and ours["contact_next"].item() == float(item[schema.CONTACT_NEXT])
        assert ours["index"].dtype == torch.int64 and ours["index"].item() == item["index"].item() == i
        assert ours["episode_index"].item() == item["episode_index"].item()
        for key in ("ft", "proprio", "action", "flow", "flow_mask", "contact_next", "ee_next", "ft_partner",
                    "proprio_partner", "has_partner"):
            assert ours[key].dtype == torch.float32, key


def _write_older_layout(root: Path, image_size: int = 32) -> tuple[Path, np.ndarray]:
    """A dataset as vt wrote them before depth left the cameras: depth a 1-channel depth video
    (observation.images.front_depth), a uint8 flow mask, the vt block inside info.json. Returns (root, the
    rendered depth of its frames)."""
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vtdata.collect import CollectConfig, simulate_episode
    from vtdata.labels import AlignmentParams

    config = CollectConfig(policy="heuristic", episodes=1, seed=0, max_steps=12, image_size=image_size,
                           alignment=AlignmentParams(seed=0))
    frames, summary = simulate_episode(config, 0)
    features = {k: dict(v) for k, v in schema.features(image_size).items()}
    features[schema.LEGACY_DEPTH] = {"dtype": "video", "shape": (image_size, image_size, 1),
                                     "names": ["height", "width", "channels"], "info": {"is_depth_map": True}}
    del features[schema.DEPTH]
    features[schema.FLOW_MASK]["dtype"] = "uint8"
    frames[schema.LEGACY_DEPTH] = frames.pop(schema.DEPTH)
    frames[schema.FLOW_MASK] = frames[schema.FLOW_MASK].astype(np.uint8)
    ds = LeRobotDataset.create("vt/old", fps=schema.FPS, features=features, root=root, use_videos=True,
                               rgb_encoder=RGBEncoderConfig(vcodec="h264", pix_fmt="yuv420p", g=2, crf=18))
    for t in range(summary["frames"]):
        ds.add_frame({**{k: frames[k][t] for k in features}, "task": schema.task_sentence(summary["peg"])})
    ds.save_episode()
    ds.finalize()
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["vt"] = {"config": config.to_dict(), "code_version": {"package": "vt 0.1.0"}}
    info_path.write_text(json.dumps(info, indent=4))
    return root, frames[schema.LEGACY_DEPTH]


def test_older_layout_is_refused_by_name_and_vt_label_rewrites_it(tmp_path, hf_cache):
    """A dataset with depth as a 1-channel camera: the loader names the fix, and the merge behind `vt label`
    rewrites it as the observation.depth array (within the depth video's 1 mm), a bool mask, meta/vt.json."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vtdata.merge import DatasetError, merge_datasets

    old, rendered = _write_older_layout(tmp_path / "old")
    with pytest.raises(DatasetError, match=r"older layout.*front_depth.*vt label"):
        TrainingSamples(old)
    merge_datasets([old], tmp_path / "new")
    info = json.loads((tmp_path / "new" / "meta" / "info.json").read_text())
    assert "vt" not in info and schema.LEGACY_DEPTH not in info["features"]
    assert info["features"][schema.DEPTH]["dtype"] == "float32"
    assert info["features"][schema.FLOW_MASK]["dtype"] == "bool"
    assert not (tmp_path / "new" / "videos" / schema.LEGACY_DEPTH).exists()
    vt = json.loads((tmp_path / "new" / "meta" / "vt.json").read_text())
    assert vt["config"]["image_size"] == 32 and "labels" in vt
    samples = TrainingSamples(tmp_path / "new")
    stock = LeRobotDataset("vt/new", root=tmp_path / "new", video_backend="pyav")
    assert len(samples) == len(stock) == len(rendered)
    for i in range(len(samples)):
        assert (samples[i]["depth"][0] - torch.from_numpy(rendered[i, ..., 0])).abs().max() <= 1e-3
        assert torch.equal(samples[i]["depth"], stock[i][schema.DEPTH].permute(2, 0, 1))
        assert stock[i][schema.FLOW_MASK].dtype == torch.bool


def test_partner_and_next_position(samples, all_samples, stock_items):
    with_partner = 0
    for i, ours in enumerate(all_samples):
        item = stock_items[i]
        partner = int(item[schema.PARTNER])
        if partner >= 0:
            with_partner += 1
            assert ours["has_partner"].item() == 1.0
            assert stock_items[partner]["episode_index"] == item["episode_index"]
            assert torch.equal(ours["ft_partner"], stock_items[partner][schema.FORCE_TORQUE])
            assert torch.equal(ours["proprio_partner"], stock_items[partner][schema.STATE])
        else:
            assert ours["has_partner"].item() == 0.0
            assert torch.equal(ours["ft_partner"], item[schema.FORCE_TORQUE])
            assert torch.equal(ours["proprio_partner"], item[schema.STATE])
        last = i + 1 == len(stock_items) or stock_items[i + 1]["episode_index"] != item["episode_index"]
        expected = item[schema.STATE][:3] if last else stock_items[i + 1][schema.STATE][:3]
        assert torch.equal(ours["ee_next"], expected)
    assert with_partner > 0


def test_touch_targets_hand_computed():
    """Tip at z 0.30, 0.20, 0.10, 0.05, 0.04 m, moving in x; the F/T label says frame 1's next cycle (so
    frame 2) is in contact, and frame 3's (frame 4): frames 0 and 1 touch at frame 2's position, frames 2
    and 3 at frame 4's, frame 4 (no contact after it) has no target."""
    from vtdata.loader import touch_targets

    ee = np.array([[0.00, 0, 0.30], [0.01, 0, 0.20], [0.02, 0, 0.10], [0.03, 0, 0.05], [0.04, 0, 0.04]])
    ee_next = np.concatenate([ee[1:], ee[-1:]])
    offset, valid = touch_targets(ee, ee_next, np.array([0.0, 1.0, 0.0, 1.0, 0.0]))
    np.testing.assert_allclose(offset, [[0.02, 0, -0.20], [0.01, 0, -0.10], [0.02, 0, -0.06], [0.01, 0, -0.01],
                                        [0, 0, 0]], atol=1e-7)
    assert valid.tolist() == [1, 1, 1, 1, 0]
    offset, valid = touch_targets(ee, ee_next, np.zeros(5))  # never touches: no target anywhere
    assert not valid.any() and not offset.any()


@pytest.fixture(scope="module")
def touching(tmp_path_factory):
    """One heuristic episode long enough to reach the box (contact-labelled frames mid-episode)."""
    from vtdata.collect import CollectConfig, collect
    from vtdata.labels import AlignmentParams

    out = tmp_path_factory.mktemp("touching") / "ds"
    collect(CollectConfig(policy="heuristic", pegs=("square",), episodes=1, seed=5, max_steps=40, image_size=32,
                          alignment=AlignmentParams(seed=0)), out, workers=1)
    samples = TrainingSamples(out)
    return [samples[i] for i in range(len(samples))]


def test_touch_targets_in_samples_follow_the_contact_labels(touching):
    """Each sample's touch target is the tip position after the first contact-labelled frame from here on,
    minus its own tip position (proprio and contact_next as the loader gives them, checked against the
    stock reader above)."""
    contact = [float(s["contact_next"]) for s in touching]
    assert sum(contact) > 0  # the box is reached
    for t, sample in enumerate(touching):
        later = [j for j in range(t, len(touching)) if contact[j] > 0.5]
        if not later:
            assert sample["has_touch"].item() == 0.0 and not sample["touch_offset"].any()
            continue
        j = later[0]
        touch = touching[j + 1]["proprio"][:3] if j + 1 < len(touching) else touching[j]["proprio"][:3]
        assert sample["has_touch"].item() == 1.0
        torch.testing.assert_close(sample["touch_offset"], touch - sample["proprio"][:3])
    assert touching[0]["has_touch"].item() == 1.0 and touching[0]["touch_offset"][2] < -0.02  # it goes down


def test_episode_subset(dataset, samples, all_samples):
    subset = TrainingSamples(dataset, episodes=[3, 1])
    assert subset.episodes == [1, 3]
    lengths = [int((samples.episode_starts[p + 1] - samples.episode_starts[p])) for p in (1, 3)]
    assert len(subset) == sum(lengths)
    for j in (0, lengths[0] - 1, lengths[0], len(subset) - 1):
        ours = subset[j]
        full = all_samples[int(ours["index"])]
        assert ours["episode_index"].item() in (1, 3)
        for key in SAMPLE_KEYS:
            assert torch.equal(ours[key], full[key]), key
    with pytest.raises(IndexError):
        subset[len(subset)]


def test_partner_in_another_episode(dataset, samples, all_samples):
    """vt's partners stay within an episode; a partner elsewhere (even outside the selection) still resolves."""
    only_first = TrainingSamples(dataset, episodes=[0])
    only_first[0]
    episode = only_first._cache[0]
    target = int(samples.episode_starts[2]) + 3  # a frame of episode 2, which is not selected
    episode.partner = episode.partner.copy()
    episode.partner[0] = target
    got = only_first[0]
    assert got["has_partner"].item() == 1.0
    assert torch.equal(got["ft_partner"], all_samples[target]["ft"])
    assert torch.equal(got["proprio_partner"], all_samples[target]["proprio"])


def test_small_cache_keeps_one_episode_and_same_values(dataset, all_samples):
    tiny = TrainingSamples(dataset, cache_mb=0.001)
    for i in (0, 79, 40, 1):
        got = tiny[i]
        for key in SAMPLE_KEYS:
            assert torch.equal(got[key], all_samples[i][key]), key
    assert len(tiny.cached_episodes()) == 1
    assert tiny.stats["episode_loads"] == 4


def test_episode_split(dataset):
    train, val = episode_split(dataset, 0.25, seed=0)
    assert (train, val) == episode_split(dataset, 0.25, seed=0)
    assert len(val) == 1 and len(train) == 3
    assert not set(train) & set(val) and sorted(train + val) == [0, 1, 2, 3]
    assert train == sorted(train) and val == sorted(val)
    assert len({tuple(episode_split(dataset, 0.25, seed=s)[1]) for s in range(12)}) > 1
    assert episode_split(dataset, 0.0, seed=3) == ([0, 1, 2, 3], [])
    assert len(episode_split(dataset, 0.9, seed=0)[0]) == 1  # train keeps at least one episode
    for bad in (-0.1, 1.0, float("nan"), "x"):
        with pytest.raises(ValueError, match="val_fraction"):
            episode_split(dataset, bad)
    # a split feeds the loader: the frames of the two sides are disjoint and cover the dataset
    t, v = TrainingSamples(dataset, episodes=train), TrainingSamples(dataset, episodes=val)
    assert len(t) + len(v) == 80


def test_block_sampler(samples):
    sampler = EpisodeBlockSampler(samples, block_episodes=2, seed=1)
    order = list(sampler)
    assert sorted(order) == list(range(len(samples)))
    assert order == list(EpisodeBlockSampler(samples, block_episodes=2, seed=1))
    starts = samples.episode_starts
    episode_of = (np.searchsorted(starts, order, side="right") - 1).tolist()
    first_seen = list(dict.fromkeys(episode_of))
    sizes = np.diff(starts)
    for b in range(0, 4, 2):  # each block holds the frames of its two episodes, and only those
        lo, hi = int(sizes[first_seen[:b]].sum()), int(sizes[first_seen[:b + 2]].sum())
        assert set(episode_of[lo:hi]) == set(first_seen[b:b + 2])
    assert episode_of[:int(sizes[first_seen[0]])] != [first_seen[0]] * int(sizes[first_seen[0]])  # mixed
    sampler.set_epoch(1)
    assert list(sampler) != order
    assert list(EpisodeBlockSampler(samples, shuffle=False)) == list(range(len(samples)))
    with pytest.raises(ValueError, match="block_episodes"):
        EpisodeBlockSampler(samples, block_episodes=0)


def test_episode_batch_sampler_gives_each_worker_its_own_episodes(samples):
    starts = samples.episode_starts
    sampler = EpisodeBatchSampler(samples, 8, num_workers=2, block_episodes=1, seed=3)
    batches = list(sampler)
    assert len(batches) == len(sampler) and batches == list(EpisodeBatchSampler(samples, 8, num_workers=2,
                                                                                  block_episodes=1, seed=3))
    frames = [i for b in batches for i in b]
    assert sorted(frames) == list(range(len(samples)))
    assert all(len(b) <= 8 for b in batches)
    episode = lambda b: set((np.searchsorted(starts, b, side="right") - 1).tolist())  # noqa: E731
    streams = [set().union(*(episode(b) for b in batches[w::2])) for w in range(2)]
    assert not streams[0] & streams[1]  # 4 episodes of 20 frames deal evenly: no episode is read by both workers
    assert len(episode(batches[0])) == 1  # frames shuffled within one-episode blocks
    assert sorted(batches[0]) != batches[0]
    sampler.set_epoch(1)
    assert list(sampler) != batches
    drop = list(EpisodeBatchSampler(samples, 16, num_workers=2, drop_last=True))
    assert all(len(b) == 16 for b in drop) and len(drop) == 4  # each stream: 40 frames -> 2 full batches
    plain = list(EpisodeBatchSampler(samples, 16, shuffle=False))
    assert [i for b in plain for i in b] == list(range(len(samples)))
    for bad in ({"batch_size": 0}, {"batch_size": 4, "num_workers": -1}, {"batch_size": 4, "block_episodes": 0}):
        with pytest.raises(ValueError):
            EpisodeBatchSampler(samples, **bad)


def test_dataloader_spawn_workers_match_main_process(dataset):
    from torch.utils.data import DataLoader

    ds = TrainingSamples(dataset)
    main = list(DataLoader(ds, batch_size=16, num_workers=0))
    spawned = list(DataLoader(ds, batch_size=16, num_workers=2, multiprocessing_context="spawn"))
    assert len(main) == len(spawned) == 5
    for a, b in zip(main, spawned):
        assert set(a) == set(SAMPLE_KEYS)
        for key in SAMPLE_KEYS:
            assert torch.equal(a[key], b[key]), key
    assert main[0]["rgb"].shape == (16, 3, 32, 32) and main[0]["ft_partner"].shape == (16, 32, 6)


def _copy_without(dataset: Path, dst: Path, *, videos: bool = True) -> Path:
    shutil.copytree(dataset / "meta", dst / "meta")
    shutil.copytree(dataset / "data", dst / "data")
    if videos:
        shutil.copytree(dataset / "videos", dst / "videos")
    return dst


def test_bad_directories(dataset, tmp_path):
    with pytest.raises(ValueError, match="not a directory"):
        TrainingSamples(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="info.json"):
        TrainingSamples(tmp_path / "empty")
    not_vt = _copy_without(dataset, tmp_path / "not-vt", videos=False)
    info = json.loads((not_vt / "meta" / "info.json").read_text())
    for key in (schema.FLOW, schema.PARTNER):
        del info["features"][key]
    (not_vt / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match=r"not a vt dataset.*label\.flow.*vt collect"):
        TrainingSamples(not_vt)
    no_videos = _copy_without(dataset, tmp_path / "no-videos", videos=False)
    with pytest.raises(ValueError, match=r"file-000\.mp4 is missing"):
        TrainingSamples(no_videos)
    with pytest.raises(ValueError, match="image_size=64"):
        TrainingSamples(dataset, image_size=64)
    with pytest.raises(ValueError, match=r"episodes \[7\]"):
        TrainingSamples(dataset, episodes=[0, 7])
    with pytest.raises(ValueError, match="video_backend"):
        TrainingSamples(dataset, video_backend="opencv")


def test_bench_load_cli(dataset, hf_cache):
    from pipelines.load_cli import add_bench_load

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true")
    common.add_argument("--quiet", action="store_true")
    parser = argparse.ArgumentParser(prog="vt")
    bench = parser.add_subparsers(dest="command").add_parser("bench").add_subparsers(dest="target")
    add_bench_load(bench, common)
    args = parser.parse_args(["bench", "load", "--dataset", str(dataset), "--frames", "40", "--stock-frames", "5",
                              "--quiet", "--json"])
    result = args.func(args)
    json.dumps(result)
    assert result["loader_samples_per_s"] > 0 and result["stock_samples_per_s"] > 0
    assert result["ratio"] == pytest.approx(result["loader_samples_per_s"] / result["stock_samples_per_s"])
    assert result["ratio_block_shuffled"] == pytest.approx(
        result["loader_block_shuffled_samples_per_s"] / result["stock_samples_per_s"])
    assert result["loader"]["sequential"]["samples"] == 40 and result["stock_samples"] == 5
    assert result["stock_method"] == "getitem+rows" and result["video_backend"] in ("torchcodec", "pyav")
    bad = parser.parse_args(["bench", "load", "--dataset", str(dataset.parent / "missing"), "--quiet"])
    with pytest.raises(ValueError, match="not a directory"):
        bad.func(bad)
