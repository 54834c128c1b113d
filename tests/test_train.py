"""Self-supervised representation training: checkpoints, split hygiene, exact resume, frozen encoder, CLI."""

import argparse
import json

import pytest
import torch
from safetensors.torch import load_file

from vtdata.collect import CollectConfig, collect
from vtdata.labels import AlignmentParams
from vtdata.loader import TrainingSamples, episode_split
from vtmodels.model import ModelConfig
from vtmodels.train import (CheckpointExistsError, FrozenEncoder, TrainConfig, load_checkpoint, normalize_batch,
                            read_metadata, train)

FILES = ("model.safetensors", "optimizer.pt", "checkpoint.json", "metrics.jsonl", "loss_curves.png")


def _config(epochs=2, **kw) -> TrainConfig:
    return TrainConfig(model=ModelConfig(z_dim=16, image_size=32), epochs=epochs, batch_size=8, **kw)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "ds"
    collect(CollectConfig(policy="mixed", pegs=("square", "round"), episodes=4, seed=0, max_steps=15, image_size=32,
                          alignment=AlignmentParams(seed=0)), out, workers=1)
    return out


@pytest.fixture(scope="module")
def straight(dataset, tmp_path_factory):
    """Two epochs straight, recording the episodes of every training batch."""
    out = tmp_path_factory.mktemp("straight")
    seen = []
    result = train(dataset, out, _config(), progress=False,
                   on_batch=lambda epoch, batch: seen.append((epoch, batch["episode_index"].tolist())))
    return out, result, seen


def test_two_epochs_write_checkpoint_and_metrics(straight, dataset):
    out, result, _ = straight
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [m["epoch"] for m in lines] == [1, 2]
    for m in lines:
        for term in ("total", "flow", "flow_mask", "contact", "align", "misalign", "ee", "kl"):
            assert m[f"train_{term}"] >= 0 and m[f"val_{term}"] >= 0
        assert m["samples_per_s"] > 0 and m["seconds"] > 0
    meta = read_metadata(out)
    assert meta["epoch"] == 2 and result["epochs_completed"] == 2
    assert meta["train_config"]["batch_size"] == 8 and meta["model_config"]["z_dim"] == 16
    assert meta["dataset"]["immutable_id"].startswith("sha256:")
    assert meta["code_version"]["package"]
    norm = meta["normalization"]
    assert len(norm["ft_mean"]) == 6 and len(norm["proprio_std"]) == 13 and min(norm["ft_std"]) >= 1e-6
    assert meta["metrics"] == lines[-1]


def test_split_by_episode_and_no_validation_episode_trained(straight, dataset):
    out, result, seen = straight
    meta = read_metadata(out)
    train_eps, val_eps = meta["split"]["train"], meta["split"]["val"]
    assert (train_eps, val_eps) == tuple(episode_split(dataset, 0.2, 1234))
    assert val_eps and not set(train_eps) & set(val_eps)
    assert sorted(train_eps + val_eps) == [0, 1, 2, 3]
    trained = {e for _, eps in seen for e in eps}
    assert trained == set(train_eps)
    frames = len(TrainingSamples(dataset, episodes=train_eps))
    assert sum(len(eps) for epoch, eps in seen if epoch == 1) == frames
    assert {epoch for epoch, _ in seen} == {1, 2}


def test_resume_equals_straight_run(straight, dataset, tmp_path):
    out, _, _ = straight
    train(dataset, tmp_path, _config(epochs=1), progress=False)
    assert read_metadata(tmp_path)["epoch"] == 1
    result = train(dataset, tmp_path, _config(epochs=2), resume=True, progress=False)
    assert result["epochs_completed"] == 2
    a, b = load_file(out / "model.safetensors"), load_file(tmp_path / "model.safetensors")
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-6, rtol=0, msg=k)
    assert [json.loads(x)["epoch"] for x in (tmp_path / "metrics.jsonl").read_text().splitlines()] == [1, 2]
    # resuming a finished run does nothing
    again = train(dataset, tmp_path, _config(epochs=2), resume=True, progress=False)
    assert again["epochs_completed"] == 2


def test_existing_checkpoint_without_resume_is_refused(straight, dataset):
    out, _, _ = straight
    before = {name: (out / name).read_bytes() for name in FILES}
    with pytest.raises(CheckpointExistsError, match="resume"):
        train(dataset, out, _config(), progress=False)
    assert {name: (out / name).read_bytes() for name in FILES} == before


def test_resume_with_different_config_names_the_field(straight, dataset):
    out, _, _ = straight
    with pytest.raises(ValueError, match=r"\blr\b"):
        train(dataset, out, _config(epochs=3, lr=1e-3), resume=True, progress=False)
    other = TrainConfig(model=ModelConfig(z_dim=8, image_size=32), epochs=3, batch_size=8)
    with pytest.raises(ValueError, match=r"model\.z_dim"):
        train(dataset, out, other, resume=True, progress=False)
    assert read_metadata(out)["epoch"] == 2


def test_train_config_validation_names_the_field():
    for field, value in (("epochs", 0), ("batch_size", -1), ("lr", 0.0), ("val_fraction", 1.0), ("seed", -3),
                         ("num_workers", 1.5)):
        with pytest.raises(ValueError, match=field):
            TrainConfig(**{field: value})
    with pytest.raises(ValueError, match="model"):
        TrainConfig(model="poe")


def _batch(dataset, episodes, n=4):
    samples = TrainingSamples(dataset, episodes=episodes)
    return torch.utils.data.default_collate([samples[i] for i in range(n)])


def test_frozen_encoder(straight, dataset):
    out, _, _ = straight
    meta = read_metadata(out)
    encoder = FrozenEncoder(out)
    assert not encoder.training and not encoder.model.training
    assert all(not p.requires_grad for p in encoder.parameters())
    encoder.train()
    assert not encoder.training and not encoder.model.training
    batch = _batch(dataset, meta["split"]["val"])
    z = encoder(batch)
    assert z.shape == (4, 16) and not z.requires_grad and torch.isfinite(z).all()
    assert torch.equal(z, encoder({k: v.clone() for k, v in batch.items()}))
    # it applies the stored normalization: the same as the raw model on a normalized batch
    model, _ = load_checkpoint(out)
    stats = {k: (torch.tensor(meta["normalization"][f"{k}_mean"]), torch.tensor(meta["normalization"][f"{k}_std"]))
             for k in ("ft", "proprio")}
    with torch.no_grad():
        torch.testing.assert_close(model.encode(normalize_batch(batch, stats)), z)


def test_load_checkpoint_restores_weights(straight):
    out, _, _ = straight
    model, meta = load_checkpoint(out)
    assert not model.training and meta["epoch"] == 2 and model.config.z_dim == 16
    stored = load_file(out / "model.safetensors")
    state = model.state_dict()
    assert stored.keys() == state.keys()
    assert all(torch.equal(stored[k], state[k]) for k in stored)


def test_cli_trains_from_a_store_reference(dataset, tmp_path, monkeypatch):
    from pipelines import repr_cli
    from vtdata.store import LocalStore

    monkeypatch.setenv("VT_HOME", str(tmp_path / "home"))
    manifest = LocalStore().publish(dataset, "tiny", "v1")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true")
    common.add_argument("--quiet", action="store_true")
    parser = argparse.ArgumentParser()
    repr_cli.register(parser.add_subparsers(dest="command"), common)
    argv = ["train-repr", "--dataset", "tiny@v1", "--out", str(tmp_path / "run"), "--modalities", "rgb,ft",
            "--fusion", "concat", "--epochs", "1", "--batch-size", "8", "--z-dim", "16", "--quiet"]
    args = parser.parse_args(argv)
    result = args.func(args)
    assert result["immutable_id"] == manifest["content_hash"] and result["epochs_completed"] == 1
    assert result["image_size"] == 32 and "val_total" in result["metrics"]
    json.dumps(result)
    meta = read_metadata(tmp_path / "run")
    assert meta["model_config"]["modalities"] == ["rgb", "ft"] and meta["model_config"]["fusion"] == "concat"
    assert meta["dataset"]["reference"] == "tiny@v1"
    bad = parser.parse_args(argv[:5] + ["--modalities", "rgb,touch"])
    with pytest.raises(ValueError, match="touch"):
        bad.func(bad)


# ---------------------------------------------------------------- data parallel, layout, resizing, losses
def test_two_processes_match_one_process(dataset, tmp_path):
    """gloo, 2 CPU processes, global batch 8 (4 + 4) against 1 process with batch 8: same weights."""
    from vtmodels.train import train_multiprocess

    config = _config(epochs=1)
    one = train(dataset, tmp_path / "one", config, progress=False)
    two = train_multiprocess(dataset, tmp_path / "two", config, 2, progress=False)
    assert two["world_size"] == 2 and two["epochs_completed"] == 1
    a, b = load_file(tmp_path / "one" / "model.safetensors"), load_file(tmp_path / "two" / "model.safetensors")
    assert a.keys() == b.keys()
    changed = 0
    init = MultimodalModelInit(config)
    for k in a:
        torch.testing.assert_close(b[k], a[k], atol=2e-5, rtol=1e-4, msg=k)
        changed += int(not torch.equal(a[k], init[k]))
    assert changed > 10  # the comparison is between trained weights, not two initializations
    m1, m2 = one["metrics"], two["metrics"]
    for key in ("train_total", "val_total", "val_flow", "val_contact"):
        assert m2[key] == pytest.approx(m1[key], rel=1e-4, abs=1e-6), key
    assert read_metadata(tmp_path / "two")["world_size"] == 2


def MultimodalModelInit(config: TrainConfig) -> dict:
    from vtmodels.model import MultimodalModel

    torch.manual_seed(config.seed)
    return {k: v.clone() for k, v in MultimodalModel(config.model).state_dict().items()}


def test_shards_cover_the_global_batch_in_order():
    from vtmodels.train import _Dist

    for n in (1, 5, 8, 9):
        for world in (1, 2, 3):
            parts = [_Dist(r, world).shard(list(range(n))) for r in range(world)]
            assert sum(parts, []) == list(range(n))
            assert max(map(len, parts)) - min(map(len, parts)) <= 1


def test_loss_shares_with_global_denominators_add_up_to_the_whole_batch():
    """Two halves scored against the whole batch's counts sum to the whole batch's terms."""
    from vtmodels.losses import compute_losses, loss_denominators
    from vtmodels.model import MultimodalModel

    torch.manual_seed(0)
    cfg = ModelConfig(z_dim=8, image_size=32)
    model = MultimodalModel(cfg).eval()
    g = torch.Generator().manual_seed(3)
    b = 6
    batch = {"rgb": torch.rand(b, 3, 32, 32, generator=g), "depth": torch.rand(b, 1, 32, 32, generator=g),
             "ft": torch.randn(b, 32, 6, generator=g), "proprio": torch.randn(b, 13, generator=g),
             "action": torch.randn(b, 3, generator=g), "flow": torch.randn(b, 2, 32, 32, generator=g),
             "flow_mask": (torch.rand(b, 1, 32, 32, generator=g) > 0.7).float(),
             "contact_next": torch.tensor([1.0, 0, 0, 1, 1, 0]), "ee_next": torch.randn(b, 3, generator=g),
             "ft_partner": torch.randn(b, 32, 6, generator=g), "proprio_partner": torch.randn(b, 13, generator=g),
             "has_partner": torch.tensor([1.0, 0, 1, 1, 0, 0])}
    with torch.no_grad():
        whole = compute_losses(model(batch), batch, cfg)
        den = loss_denominators(batch, cfg)
        assert float(den["partner_rows"]) == 3 and float(den["rows"]) == 6
        halves = [{k: v[s] for k, v in batch.items()} for s in (slice(0, 2), slice(2, 6))]
        parts = [compute_losses(model(h), h, cfg, den) for h in halves]
    for k in whole:
        torch.testing.assert_close(parts[0][k] + parts[1][k], whole[k], atol=1e-5, rtol=1e-5, msg=k)
    # and the flow term is the hand-computed mean endpoint error over valid pixels, times its weight
    with torch.no_grad():
        flow = model(batch)["flow"]
    mask = batch["flow_mask"][:, 0] > 0
    epe = (flow - batch["flow"]).pow(2).sum(1).sqrt()[mask].mean()
    torch.testing.assert_close(whole["flow"], cfg.flow_weight * epe, atol=1e-5, rtol=1e-5)


def test_channels_last_computes_the_same():
    from vtmodels.losses import compute_losses
    from vtmodels.model import MultimodalModel
    from vtmodels.train import prepare_batch

    torch.manual_seed(0)
    cfg = ModelConfig(image_size=64)
    nchw = MultimodalModel(cfg).eval()
    cl = MultimodalModel(cfg).eval()
    cl.load_state_dict(nchw.state_dict())
    cl = cl.to(memory_format=torch.channels_last)
    from vtmodels.bench import synthetic_batch

    raw = synthetic_batch(4, 64)
    stats = {"ft": (torch.zeros(6), torch.ones(6)), "proprio": (torch.zeros(13), torch.ones(13))}
    a_in, b_in = prepare_batch(raw, stats, cfg, channels_last=False), prepare_batch(raw, stats, cfg)
    assert b_in["rgb"].is_contiguous(memory_format=torch.channels_last) and a_in["rgb"].is_contiguous()
    with torch.no_grad():
        a, b = nchw(a_in), cl(b_in)
    for k in ("z", "flow", "contact_logit", "align_logit_misaligned", "ee_next"):
        torch.testing.assert_close(b[k], a[k], atol=1e-4, rtol=1e-4, msg=k)
    torch.testing.assert_close(compute_losses(b, b_in, cfg)["total"], compute_losses(a, a_in, cfg)["total"],
                               atol=1e-4, rtol=1e-4)


def test_resize_scales_flow_by_hand():
    from vtmodels.train import resize_batch

    flow = torch.zeros(1, 2, 32, 32)
    flow[:, 0], flow[:, 1] = 2.0, -1.0
    mask = torch.zeros(1, 1, 32, 32)
    mask[..., :16, :] = 1
    out = resize_batch({"rgb": torch.full((1, 3, 32, 32), 0.25), "depth": torch.full((1, 1, 32, 32), 1.5),
                        "flow": flow, "flow_mask": mask}, 16)
    assert out["flow"].shape == (1, 2, 16, 16)
    assert torch.allclose(out["flow"][:, 0], torch.tensor(1.0))
    assert torch.allclose(out["flow"][:, 1], torch.tensor(-0.5))
    assert out["flow_mask"][0, 0, :8].eq(1).all() and out["flow_mask"][0, 0, 8:].eq(0).all()
    assert torch.allclose(out["rgb"], torch.tensor(0.25)) and torch.allclose(out["depth"], torch.tensor(1.5))


def test_trainer_overfits_a_tiny_dataset(dataset, tmp_path):
    """All 60 frames of the tiny dataset, no validation split: the training loss falls by 5x in 20 epochs (to
    0.15 of the first epoch's on this machine; 0.07 after 40).

    Alignment and KL are weighted 0 here: at 32 px a frame and its partner 2-10 steps away look the same,
    so the alignment task is not learnable at this size (it is at 128 px, see results/representation.md).
    """
    model = ModelConfig(z_dim=16, image_size=32, align_weight=0.0, misalign_weight=0.0, kl_weight=0.0)
    config = TrainConfig(model=model, epochs=20, batch_size=10, lr=3e-3, val_fraction=0.0)
    result = train(dataset, tmp_path / "run", config, progress=False)
    lines = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert result["split"]["val"] == [] and "val_total" not in lines[-1]
    first, last = lines[0]["train_total"], lines[-1]["train_total"]
    assert last < first / 5, [round(m["train_total"], 3) for m in lines]


# ---------------------------------------------------------------- evaluation, frozen encoder, bad input
def test_eval_repr_against_hand_computed_baselines(straight, dataset):
    from vtmodels.evaluate import evaluate

    out, _, _ = straight
    val = read_metadata(out)["split"]["val"]
    result = evaluate(out, dataset, progress=False)
    samples = TrainingSamples(dataset, episodes=val)
    assert result["frames"] == len(samples) and "validation" in result["episodes"]
    flows = torch.stack([samples[i]["flow"] for i in range(len(samples))])
    masks = torch.stack([samples[i]["flow_mask"] for i in range(len(samples))])[:, 0] > 0.5
    zero = torch.linalg.vector_norm(flows, dim=1)[masks].mean().item()
    assert result["flow_zero_epe_px"] == pytest.approx(zero, rel=1e-5)
    assert result["flow_epe_ratio"] == pytest.approx(result["flow_epe_px"] / zero, rel=1e-5)
    contact = torch.stack([samples[i]["contact_next"] for i in range(len(samples))]).numpy()
    p = float(contact.mean())
    assert result["contact_majority_accuracy"] == pytest.approx(max(p, 1 - p))
    for key in ("contact_accuracy", "align_accuracy", "align_accuracy_aligned", "align_accuracy_misaligned"):
        assert 0.0 <= result[key] <= 1.0
    assert result["ee_error_mm"] > 0 and result["ee_no_motion_error_mm"] >= 0


def test_touch_target_trains_and_is_evaluated_against_the_best_constant(tmp_path):
    """vt's hindsight touch target: with touch_weight > 0 the loss has a touch term, the checkpoint records
    the weight, and the held-out evaluation reports the touch error next to the best constant (the held-out
    frames' mean offset), computed here by hand from the loader's samples."""
    import numpy as np

    from vtmodels.evaluate import evaluate

    data = tmp_path / "ds"
    collect(CollectConfig(policy="heuristic", pegs=("square",), episodes=2, seed=5, max_steps=40, image_size=32,
                          alignment=AlignmentParams(seed=0)), data, workers=1)
    model = ModelConfig(z_dim=16, image_size=32, touch_weight=1.0)
    train(data, tmp_path / "m", TrainConfig(model=model, epochs=1, batch_size=8, val_fraction=0.5), progress=False)
    meta = read_metadata(tmp_path / "m")
    assert meta["model_config"]["touch_weight"] == 1.0
    lines = [json.loads(x) for x in (tmp_path / "m" / "metrics.jsonl").read_text().splitlines()]
    assert lines[-1]["train_touch"] > 0
    result = evaluate(tmp_path / "m", data, progress=False)
    samples = TrainingSamples(data, episodes=meta["split"]["val"])
    offsets = np.array([samples[i]["touch_offset"].numpy() for i in range(len(samples))
                        if samples[i]["has_touch"] > 0.5], np.float64)
    assert result["touch_frames"] == len(offsets) > 0
    const = offsets.mean(axis=0)
    assert result["touch_mean_baseline_mm"] == pytest.approx(np.linalg.norm(offsets - const, axis=1).mean() * 1e3,
                                                             rel=1e-4)
    assert result["touch_xy_mean_baseline_mm"] == pytest.approx(
        np.linalg.norm((offsets - const)[:, :2], axis=1).mean() * 1e3, rel=1e-4)
    assert result["touch_error_mm"] > 0 and result["touch_xy_error_mm"] > 0


def test_eval_repr_cli_writes_eval_json_and_the_card(straight, dataset, tmp_path):
    import shutil

    from pipelines.cli import main

    out, _, _ = straight
    model = tmp_path / "model"
    shutil.copytree(out, model)
    assert main(["eval-repr", "--model", str(model), "--dataset", str(dataset), "--quiet", "--json"]) == 0
    stored = json.loads((model / "eval.json").read_text())
    assert stored["frames"] > 0 and "flow_epe_px" in stored
    # no path of this machine: the model by its weights, the dataset by reference or portable path
    assert stored["model"] == f"<outside the repository>/{model.name}" and stored["dataset_path"] == stored["dataset"]
    assert str(tmp_path) not in json.dumps(stored) and str(dataset.parent) not in json.dumps(stored)
    assert stored["model_weights_sha256"] == read_metadata(model)["files"]["model.safetensors"]
    assert stored["code_version"]["git_commit"]
    card = (model / "README.md").read_text()
    assert "rgb" in card and read_metadata(model)["dataset"]["immutable_id"] in card


def test_frozen_encoder_takes_one_observation(straight, dataset):
    out, _, _ = straight
    encoder = FrozenEncoder(out)
    batch = _batch(dataset, read_metadata(out)["split"]["val"], n=3)
    z = encoder(batch)
    one = encoder({k: v[1] for k, v in batch.items()})
    assert one.shape == (16,)
    torch.testing.assert_close(one, z[1], atol=1e-5, rtol=1e-5)
    with pytest.raises(KeyError, match="depth"):
        encoder({k: v for k, v in batch.items() if k != "depth"})


def _without_feature(dataset, tmp_path, key):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(dataset, copy)
    info_path = copy / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    del info["features"][key]
    info_path.write_text(json.dumps(info))
    return copy


def test_missing_modality_or_label_is_refused_before_training(dataset, tmp_path):
    from vtmodels.train import SchemaMismatchError, check_dataset_for_model

    no_depth = _without_feature(dataset, tmp_path, "observation.depth")
    with pytest.raises(SchemaMismatchError, match=r"observation\.depth \(for the depth modality\).*--modalities"):
        train(no_depth, tmp_path / "run", _config(), progress=False)
    assert not (tmp_path / "run").exists()
    check_dataset_for_model(no_depth, ModelConfig(modalities=("rgb", "ft", "proprio"), image_size=32))
    no_contact = _without_feature(dataset, tmp_path / "b", "label.contact_next")
    with pytest.raises(SchemaMismatchError, match="contact_next"):
        check_dataset_for_model(no_contact, ModelConfig(image_size=32))


def test_schema_mismatch_and_unknown_reference(straight, dataset, tmp_path, monkeypatch):
    from pipelines.cli import main
    from vtmodels.train import SchemaMismatchError, check_dataset_for_model

    with pytest.raises(SchemaMismatchError, match="proprio_dim is 8"):
        check_dataset_for_model(dataset, ModelConfig(image_size=32, proprio_dim=8))
    monkeypatch.setenv("VT_HOME", str(tmp_path / "empty-home"))
    out, _, _ = straight
    for argv in (["train-repr", "--dataset", "nosuch@v9", "--out", str(tmp_path / "r")],
                 ["eval-repr", "--model", str(out), "--dataset", "nosuch@v9"],
                 ["eval-repr", "--model", str(tmp_path / "no-model"), "--dataset", str(dataset)]):
        assert main(argv + ["--quiet"]) == 2
    assert not (tmp_path / "r").exists()


def test_motion_mask_by_hand():
    """The mask head learns where the scene moves: valid and |flow| > MOTION_PX; static or invalid: 0."""
    from vtmodels.losses import MOTION_PX, motion_mask

    flow = torch.zeros(1, 2, 2, 2)
    flow[0, :, 0, 0] = torch.tensor([0.3, -0.4])  # moves 0.5 px
    flow[0, :, 0, 1] = torch.tensor([MOTION_PX / 2, 0.0])  # below the threshold
    flow[0, :, 1, 0] = torch.tensor([2.0, 0.0])  # moves but invalid
    valid = torch.tensor([[[[1.0, 1.0], [0.0, 1.0]]]])
    assert motion_mask(flow, valid).tolist() == [[[[1.0, 0.0], [0.0, 0.0]]]]


def test_bad_device_is_named():
    from vtmodels.train import _device

    with pytest.raises(ValueError, match="'gpu0'.*cpu, cuda"):
        _device("gpu0")
    with pytest.raises(ValueError, match="'meta'"):
        _device("meta")
    assert _device("cpu").type == "cpu"
