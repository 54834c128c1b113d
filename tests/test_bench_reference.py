"""The released-layers reference model (vtmodels.reference), the FLOP counter and `vt bench train`'s model part."""

import argparse

import pytest
import torch
from torch import nn

from vtmodels.bench import bench_model, count_flops, model_flops_per_sample, synthetic_batch
from vtmodels.reference import ReferenceModel, ReferenceTrainer, reference_batch, reference_losses

torch.set_num_threads(1)

# ../shared/reference/paper.md, "Architecture in the released code".
TABLE_COUNTS = {"image_encoder": 456_160, "depth_encoder": 474_112, "ft_encoder": 87_728,
                "proprio_encoder": 43_744, "action_encoder": 1_216, "flow_decoder": 307_682}
TABLE_TOTAL = 1_435_256
TABLE_IMAGE_FT_PROPRIO = 587_632


def n_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_reference_parameter_counts_match_the_table():
    model = ReferenceModel(128)
    counts = model.part_parameter_counts()
    for part, expected in TABLE_COUNTS.items():
        assert counts[part] == expected, part
    assert counts["image_encoder"] + counts["ft_encoder"] + counts["proprio_encoder"] == TABLE_IMAGE_FT_PROPRIO
    # Rows the table gives no count for, from their stated layer sizes:
    assert counts["action_feature"] == (160 * 128 + 128) + (128 * 128 + 128)
    assert counts["contact_head"] == counts["pairing_head"] == 129
    assert counts["ee_head"] == (128 * 128 + 128) + (128 * 64 + 64) + (64 * 32 + 32) + (32 * 4 + 4)
    assert counts["fusion"] == 2 * 128  # the fixed prior's mean and variance, held as untrained parameters
    assert sum(counts.values()) == n_params(model) == TABLE_TOTAL
    assert sum(p.numel() for p in model.parameters() if p.requires_grad) == TABLE_TOTAL - 256


def test_reference_shapes_at_128_px():
    model = ReferenceModel(128).eval()
    batch = reference_batch(synthetic_batch(2, 128))
    assert batch["proprio"].shape == (2, 8) and batch["action"].shape == (2, 4) and batch["ee_next"].shape == (2, 4)
    assert batch["paired"].tolist() == [1.0, 0.0]
    skips = model.image_encoder(batch["rgb"])[1]
    assert [tuple(s.shape[1:]) for s in skips] == [(32, 32, 32), (64, 16, 16), (64, 8, 8), (128, 4, 4), (128, 2, 2)]
    with torch.no_grad():
        out = model(batch)
    assert out["flow"].shape == (2, 2, 128, 128) and out["flow_mask_logit"].shape == (2, 1, 128, 128)
    assert out["z"].shape == (2, 128) and out["contact_logit"].shape == (2,) and out["ee_next"].shape == (2, 4)


def test_reference_unpaired_rows_take_the_partner_haptics():
    raw = synthetic_batch(4, 32)
    batch = reference_batch(raw)
    assert torch.equal(batch["ft"][0::2], raw["ft"][0::2]) and torch.equal(batch["ft"][1::2], raw["ft_partner"][1::2])
    assert torch.equal(batch["proprio"][1::2], raw["proprio_partner"][1::2, :8])
    assert torch.equal(batch["action"][:, :3], raw["action"]) and batch["action"][:, 3].eq(0).all()


def test_reference_trains_on_a_fixed_batch():
    trainer = ReferenceTrainer(64, seed=0)
    raw = synthetic_batch(4, 64, seed=1)
    before = [p.detach().clone() for p in trainer.model.parameters()]
    losses = []
    for _ in range(5):
        torch.manual_seed(0)  # the same z noise every step: the loss moves only with the weights
        losses.append(trainer.step(raw))
    assert all(torch.isfinite(torch.tensor(losses)))
    assert losses[-1] < losses[0], losses
    changed = [not torch.equal(b, p) for b, p in zip(before, trainer.model.parameters())]
    frozen = [not p.requires_grad for p in trainer.model.parameters()]
    assert all(c != f for c, f in zip(changed, frozen))  # every trained tensor moved, the prior did not
    terms = reference_losses(trainer.model(reference_batch(raw)), reference_batch(raw))
    assert set(terms) == {"flow", "flow_mask", "kl", "contact", "paired", "unpaired", "ee", "total"}


def test_count_flops_by_hand():
    conv = nn.Conv2d(3, 8, 3, padding=1)
    x = torch.randn(1, 3, 5, 5)
    assert count_flops(lambda: conv(x)) == 2 * (8 * 5 * 5) * (3 * 3 * 3)  # 5400 MACs
    # backward: the weight gradient only (the input needs none), as many MACs again
    assert count_flops(lambda: conv(x).sum().backward()) == 2 * 2 * 5400
    linear = nn.Linear(10, 4)
    x = torch.randn(2, 10)
    assert count_flops(lambda: linear(x)) == 2 * 2 * 10 * 4  # 80 MACs
    assert count_flops(lambda: linear(x.requires_grad_()).sum().backward()) == 3 * 160  # + input and weight grads
    deconv = nn.ConvTranspose2d(2, 3, 4, 2, 1)
    x = torch.randn(1, 2, 3, 3)
    assert count_flops(lambda: deconv(x)) == 2 * (2 * 3 * 3) * (3 * 4 * 4)  # each input value into 3 x 4 x 4


def _hook_macs(model: nn.Module, run) -> int:
    """Independent count: multiply-accumulates of every Conv1d/Conv2d/ConvTranspose2d/Linear, by forward hooks."""
    total = 0

    def hook(module, inputs, output):
        nonlocal total
        if isinstance(module, nn.ConvTranspose2d):
            total += inputs[0].numel() * module.out_channels * module.kernel_size[0] * module.kernel_size[1]
        elif isinstance(module, (nn.Conv1d, nn.Conv2d)):
            total += output.numel() * module.in_channels * int(torch.tensor(module.kernel_size).prod())
        else:
            total += output.numel() * module.in_features

    handles = [m.register_forward_hook(hook) for m in model.modules()
               if isinstance(m, (nn.Conv1d, nn.Conv2d, nn.ConvTranspose2d, nn.Linear))]
    try:
        run()
    finally:
        for h in handles:
            h.remove()
    return total


def test_flops_per_sample_agree_with_a_layer_by_layer_count():
    flops = model_flops_per_sample(64)
    model = ReferenceModel(64).train()
    batch = reference_batch(synthetic_batch(2, 64))
    macs = _hook_macs(model, lambda: model(batch))  # batch of 2
    assert flops["reference"]["forward"] * 1e6 == pytest.approx(2 * macs / 2)
    for name in ("reference", "vt"):
        f = flops[name]
        # backward: weight and input gradients (about 2x forward), minus the input layers' input gradients
        assert 2.5 * f["forward"] < f["forward_backward"] < 3 * f["forward"], name
    assert flops["vt"]["forward"] == pytest.approx(flops["reference"]["forward"], rel=0.05)


@pytest.fixture(scope="module")
def tiny_bench():
    return bench_model(batch_size=2, image_size=32, steps=1, repeats=1)


def test_bench_model_times_three_variants_side_by_side(tiny_bench):
    r = tiny_bench
    variants = ("reference", "vt_default_nchw", "vt_channels_last")
    assert set(r["samples_per_s"]) == set(r["runs"]) == set(r["gflop_per_s"]) == set(variants)
    assert all(len(r["runs"][v]) == 1 and r["samples_per_s"][v] > 0 for v in variants)
    sps = r["samples_per_s"]
    for v in ("vt_default_nchw", "vt_channels_last"):
        assert r["vs_reference"][v] == pytest.approx(sps[v] / sps["reference"])
    assert r["channels_last_vs_default"] == pytest.approx(sps["vt_channels_last"] / sps["vt_default_nchw"])
    assert r["parameters"]["reference"] == n_params(ReferenceModel(32))
    fl = r["mflop_per_sample"]
    assert r["gflop_per_s"]["reference"] == pytest.approx(sps["reference"] * fl["reference"]["forward_backward"] / 1e3)
    assert r["gflop_per_s"]["vt_channels_last"] == pytest.approx(
        sps["vt_channels_last"] * fl["vt"]["forward_backward"] / 1e3)
    assert r["matmul_gflop_per_s"] > 0
    assert r["bound_samples_per_s"]["vt"] == pytest.approx(r["matmul_gflop_per_s"] * 1e3 / fl["vt"]["forward_backward"])
    assert "reference_samples_per_s" not in r  # no fixed figure from another machine any more


def test_bench_train_cli_prints_the_side_by_side_figures(tiny_bench, monkeypatch, capsys):
    import vtmodels.bench
    from pipelines.repr_cli import cmd_bench_train

    loader = {"dataset": "tmp", "frames": 10, "image_size": 32, "batch_size": 2, "samples_per_s":
              {"memory": 2.0, "loader": 1.0}, "loader_over_memory": 0.5, "slowdown_percent": 50.0,
              "cold_loader_samples_per_s": 0.5}
    monkeypatch.setattr(vtmodels.bench, "bench_train", lambda *a, **k: {"model": tiny_bench, "loader": loader})
    args = argparse.Namespace(dataset=None, batch_size=2, image_size=32, steps=1, repeats=1, episodes=1,
                              max_steps=1, quiet=True)
    cmd_bench_train(args)
    out = capsys.readouterr().out
    assert "reference (released layers, NCHW)" in out and "x reference" in out and "GFLOP/s" in out
    assert "released model's" not in out  # the old fixed 76 samples/s is gone
