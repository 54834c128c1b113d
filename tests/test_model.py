"""Tests of the vtmodels model: shapes, parameter counts, modality removal, fusion, losses, overfitting."""

import dataclasses
import math

import pytest
import torch
import torch.nn.functional as F

from vtmodels.encoders import CausalConv1d, ForceTorqueEncoder
from vtmodels.fusion import ConcatFusion, PoEFusion, product_of_experts
from vtmodels.losses import compute_losses, flow_endpoint_error
from vtmodels.model import DEFAULT_MODALITIES, ModelConfig, MultimodalModel

torch.set_num_threads(1)

CONFIGS = {
    "all": DEFAULT_MODALITIES,
    "vision": ("rgb", "depth"),
    "haptics": ("ft", "proprio"),
    "rgb": ("rgb",),
    "depth": ("depth",),
    "ft": ("ft",),
    "proprio": ("proprio",),
}

# Paper / released-code table (z_dim = 128) next to what this implementation gives.
PAPER_COUNTS = {"rgb": 456_160, "depth": 474_112, "ft": 87_728, "proprio": 43_744}
OUR_COUNTS = {
    "rgb": 456_160,  # identical architecture
    "depth": 474_112,  # identical architecture
    "ft": 87_728,  # identical count: 4 causal convs + the 5th (k=2 on the length-2 map) written as Linear(256, 256)
    "proprio": 43_904,  # 13 inputs instead of 8: +5 x 32 = +160
}


def make_batch(batch_size=2, size=64, partner=True, seed=0):
    g = torch.Generator().manual_seed(seed)
    b = {
        "rgb": torch.rand(batch_size, 3, size, size, generator=g),
        "depth": torch.rand(batch_size, 1, size, size, generator=g) + 0.5,
        "ft": torch.randn(batch_size, 32, 6, generator=g),
        "proprio": torch.randn(batch_size, 13, generator=g),
        "action": torch.randn(batch_size, 3, generator=g),
        "flow": torch.randn(batch_size, 2, size, size, generator=g),
        "flow_mask": (torch.rand(batch_size, 1, size, size, generator=g) > 0.5).float(),
        "contact_next": (torch.rand(batch_size, generator=g) > 0.5).float(),
        "has_partner": torch.ones(batch_size),
        "ee_next": torch.randn(batch_size, 3, generator=g),
    }
    if partner:
        b["ft_partner"] = torch.randn(batch_size, 32, 6, generator=g)
        b["proprio_partner"] = torch.randn(batch_size, 13, generator=g)
    return b


def n_params(module):
    return sum(p.numel() for p in module.parameters())


# ---------------------------------------------------------------- config validation
def test_config_validation():
    with pytest.raises(ValueError, match="allowed modalities"):
        ModelConfig(modalities=("rgb", "touch"))
    with pytest.raises(ValueError, match="at least one modality"):
        ModelConfig(modalities=())
    with pytest.raises(ValueError, match="fusion"):
        ModelConfig(fusion="sum")
    with pytest.raises(ValueError, match="duplicate"):
        ModelConfig(modalities=("ft", "ft"))
    with pytest.raises(ValueError, match="z_dim"):
        ModelConfig(z_dim=0)
    cfg = ModelConfig(modalities=["proprio", "rgb"])
    assert cfg.modalities == ("rgb", "proprio")  # canonical order
    assert cfg.has_flow and cfg.has_alignment
    assert not ModelConfig(modalities=("ft", "proprio")).has_flow
    assert not ModelConfig(modalities=("rgb", "depth")).has_alignment
    assert not ModelConfig(modalities=("ft", "proprio")).has_alignment
    # default loss weights of the paper
    d = ModelConfig()
    assert (d.flow_weight, d.flow_mask_weight, d.contact_weight, d.align_weight, d.misalign_weight,
            d.ee_weight, d.kl_weight) == (10.0, 1.0, 1.0, 0.5, 0.5, 1.0, 0.05)


# ---------------------------------------------------------------- shapes
@pytest.mark.parametrize("fusion", ["poe", "concat"])
@pytest.mark.parametrize("name", list(CONFIGS))
@pytest.mark.parametrize("size", [128, 64])
def test_output_shapes(name, fusion, size):
    torch.manual_seed(0)
    cfg = ModelConfig(modalities=CONFIGS[name], fusion=fusion, image_size=size)
    model = MultimodalModel(cfg)
    for batch_size in (1, 4):
        batch = make_batch(batch_size, size)
        out = model(batch)
        z = cfg.z_dim
        assert out["z"].shape == (batch_size, z)
        assert out["action_feature"].shape == (batch_size, z)
        assert out["contact_logit"].shape == (batch_size,)
        assert out["ee_next"].shape == (batch_size, 3)
        assert ("mu" in out) == ("var" in out) == (fusion == "poe")
        if fusion == "poe":
            assert out["mu"].shape == out["var"].shape == (batch_size, z)
            assert bool((out["var"] > 0).all())
        if cfg.has_flow:
            assert out["flow"].shape == (batch_size, 2, size, size)
            assert out["flow_mask_logit"].shape == (batch_size, 1, size, size)
        else:
            assert "flow" not in out and "flow_mask_logit" not in out and model.flow_decoder is None
        if cfg.has_alignment:
            assert out["align_logit"].shape == (batch_size,)
            assert out["align_logit_misaligned"].shape == (batch_size,)
        else:
            assert "align_logit" not in out and "align_logit_misaligned" not in out
        losses = compute_losses(out, batch, cfg)
        assert all(torch.isfinite(v) for v in losses.values())
        model.eval()
        with torch.no_grad():
            z_eval = model.encode({k: v for k, v in batch.items() if k != "action"})
        model.train()
        assert z_eval.shape == (batch_size, z)


def test_encode_eval_is_mean_and_deterministic():
    model = MultimodalModel(ModelConfig(image_size=64)).eval()
    batch = make_batch(2, 64)
    with torch.no_grad():
        z1, z2 = model.encode(batch), model.encode(batch)
        dist = model.encode_distribution(batch)
    torch.testing.assert_close(z1, z2)
    torch.testing.assert_close(z1, dist["mu"])
    model.train()
    with torch.no_grad():
        assert not torch.allclose(model.encode(batch), model.encode(batch))


def test_misaligned_pair_reuses_images_and_needs_all_partners():
    torch.manual_seed(0)
    model = MultimodalModel(ModelConfig(image_size=64)).eval()
    batch = make_batch(2, 64)
    with torch.no_grad():
        out = model(batch)
        # Same haptics as partner -> the misaligned logit equals the aligned one.
        same = dict(batch, ft_partner=batch["ft"], proprio_partner=batch["proprio"])
        out_same = model(same)
    torch.testing.assert_close(out_same["align_logit_misaligned"], out_same["align_logit"])
    assert not torch.allclose(out["align_logit_misaligned"], out["align_logit"])
    no_partner = {k: v for k, v in batch.items() if not k.endswith("_partner")}
    assert "align_logit_misaligned" not in model(no_partner)
    with pytest.raises(KeyError, match="proprio_partner"):
        model({k: v for k, v in batch.items() if k != "proprio_partner"})


def test_other_image_sizes_and_z_dims():
    for size in (32, 224):
        model = MultimodalModel(ModelConfig(image_size=size, modalities=("rgb", "depth", "ft")))
        out = model(make_batch(1, size))
        assert out["flow"].shape == (1, 2, size, size)
    with pytest.raises(ValueError, match="rgb must be"):
        MultimodalModel(ModelConfig(image_size=64))(make_batch(1, 32))


@pytest.mark.parametrize("fusion", ["poe", "concat"])
@pytest.mark.parametrize("z_dim", [32, 256])
def test_z_dims(fusion, z_dim):
    cfg = ModelConfig(fusion=fusion, z_dim=z_dim, image_size=64)
    model = MultimodalModel(cfg)
    for batch_size in (1, 3):
        batch = make_batch(batch_size, 64)
        out = model(batch)
        assert out["z"].shape == (batch_size, z_dim)
        assert out["flow"].shape == (batch_size, 2, 64, 64)
        assert torch.isfinite(compute_losses(out, batch, cfg)["total"])


# ---------------------------------------------------------------- parameter counts
def test_encoder_parameter_counts_vs_paper():
    model = MultimodalModel(ModelConfig())
    counts = model.encoder_parameter_counts()
    assert counts == OUR_COUNTS
    for m in ("rgb", "depth", "ft"):
        assert counts[m] == PAPER_COUNTS[m]
    assert abs(counts["proprio"] - PAPER_COUNTS["proprio"]) / PAPER_COUNTS["proprio"] < 0.01
    # image + F/T + proprio: paper 587,632; here 587,792 (+160 from the 13-D proprio).
    assert counts["rgb"] + counts["ft"] + counts["proprio"] == 587_792
    assert n_params(model.action_encoder) == 1_184  # paper 1,216 with a 4-D action
    # Flow decoder: paper 307,682; here 242,146 (aligned skips, no second 64->64 deconv at conv6).
    assert n_params(model.flow_decoder) == 242_146
    assert n_params(model.fusion) == 0  # PoE prior is a buffer


@pytest.mark.parametrize("fusion", ["poe", "concat"])
def test_switching_a_modality_off_removes_exactly_its_encoder(fusion):
    z = 128
    full = MultimodalModel(ModelConfig(fusion=fusion))
    counts = full.encoder_parameter_counts()
    total = n_params(full)
    for m in DEFAULT_MODALITIES:
        reduced = MultimodalModel(ModelConfig(modalities=tuple(x for x in DEFAULT_MODALITIES if x != m),
                                              fusion=fusion))
        assert m not in reduced.encoders
        expected = counts[m]
        if m == "rgb":
            expected += n_params(full.flow_decoder)  # no rgb -> no flow head either
        if fusion == "concat":
            expected += 2 * z * z  # one fewer 2 z-wide block at the fusion MLP's input
        assert total - n_params(reduced) == expected, m


# ---------------------------------------------------------------- fusion
def test_poe_single_expert_with_prior_by_hand():
    fusion = PoEFusion(z_dim=2).eval()
    mu_e = torch.tensor([[2.0, -1.0]])
    var_e = torch.tensor([[0.5, 3.0]])
    raw = torch.log(torch.expm1(var_e))  # softplus^-1
    out = fusion([torch.cat([mu_e, raw], dim=-1)])
    # Two experts: (mu_e, var_e) and the prior (0, 1).
    var = 1.0 / (1.0 / var_e + 1.0)
    mu = var * (mu_e / var_e + 0.0 / 1.0)
    torch.testing.assert_close(out["var"], var)  # [1/3, 3/4]
    torch.testing.assert_close(out["mu"], mu)  # [4/3, -1/4]
    torch.testing.assert_close(out["var"], torch.tensor([[1 / 3, 0.75]]))
    torch.testing.assert_close(out["mu"], torch.tensor([[4 / 3, -0.25]]))
    torch.testing.assert_close(out["z"], out["mu"])  # eval -> mean
    m, v = product_of_experts(torch.tensor([[[1.0], [3.0]]]), torch.tensor([[[1.0], [1.0]]]))
    torch.testing.assert_close((m, v), (torch.tensor([[2.0]]), torch.tensor([[0.5]])))


def test_concat_fusion_batch_one():
    fusion = ConcatFusion(3, 32)
    assert fusion([torch.randn(1, 64) for _ in range(3)])["z"].shape == (1, 32)


def test_ft_encoder_sees_the_whole_window():
    enc = ForceTorqueEncoder(16)
    x = torch.randn(2, 32, 6, requires_grad=True)
    enc(x).sum().backward()
    assert bool((x.grad.abs().sum(dim=(0, 2)) > 0).all())  # every one of the 32 samples matters
    conv = CausalConv1d(1, 1, 2, 2)
    y = torch.randn(1, 1, 5, requires_grad=True)
    assert conv(y).shape[-1] == 3
    conv(y)[..., -1].sum().backward()  # the last output depends on the newest two samples only
    assert y.grad[0, 0, :3].abs().sum() == 0 and bool((y.grad[0, 0, 3:] != 0).all())


# ---------------------------------------------------------------- gradients
def test_frozen_encoders_get_no_gradient():
    cfg = ModelConfig(image_size=64)
    model = MultimodalModel(cfg)
    model.freeze_representation()
    batch = make_batch(2, 64)
    losses = compute_losses(model(batch), batch, cfg)
    losses["total"].backward()
    for p in model.representation_parameters():
        assert not p.requires_grad and p.grad is None
    heads = [model.flow_decoder, model.contact_head, model.align_head, model.ee_head,
             model.action_feature, model.action_encoder]
    for head in heads:
        assert all(p.grad is not None for p in head.parameters())
    assert any(float(p.grad.abs().sum()) > 0 for p in model.flow_decoder.parameters())


# ---------------------------------------------------------------- losses
def test_touch_head_only_when_weighted_and_its_loss_counts_rows_with_a_target():
    from vtmodels.losses import TOUCH_SCALE_M
    from vtmodels.train import model_config_to_dict

    plain, touch = ModelConfig(z_dim=16, image_size=32), ModelConfig(z_dim=16, image_size=32, touch_weight=2.0)
    assert MultimodalModel(plain).touch_head is None and "touch_weight" not in model_config_to_dict(plain)
    m = MultimodalModel(touch)
    assert model_config_to_dict(touch)["touch_weight"] == 2.0
    extra = sum(p.numel() for p in m.touch_head.parameters())
    assert extra == 16 * 128 + 128 + 128 * 64 + 64 + 64 * 3 + 3
    assert sum(p.numel() for p in m.parameters()) - sum(p.numel() for p in MultimodalModel(plain).parameters()) \
        == extra
    b = 4
    target = torch.tensor([[0.05, 0.0, -0.10], [0.0, 0.1, 0.0], [9.0, 9.0, 9.0], [0.02, -0.02, 0.01]])
    has = torch.tensor([1.0, 1.0, 0.0, 1.0])  # row 2 has no target: its (absurd) value must not count
    pred = target / TOUCH_SCALE_M
    pred[2] = 0.0
    pred[3, 0] += 1.0  # one unit (5 cm) off in x on row 3
    outputs = {"contact_logit": torch.zeros(b), "ee_next": torch.zeros(b, 3), "touch_offset": pred}
    batch = {"contact_next": torch.zeros(b), "ee_next": torch.zeros(b, 3), "touch_offset": target, "has_touch": has}
    cfg = ModelConfig(z_dim=16, image_size=32, modalities=("proprio",), fusion="concat", touch_weight=2.0)
    losses = compute_losses(outputs, batch, cfg)
    assert losses["touch"].item() == pytest.approx(2.0 * 1.0 / (3 * 3))  # weight x one unit^2 / (3 rows x 3 axes)
    assert "touch" not in compute_losses(outputs, batch, dataclasses.replace(cfg, touch_weight=0.0))


def test_losses_zero_for_perfect_prediction():
    cfg = ModelConfig()
    big = 30.0
    b, h = 2, 8
    target_flow = torch.randn(b, 2, h, h)
    mask = torch.zeros(b, 1, h, h)
    mask[:, :, 2:6, 2:6] = 1
    contact = torch.tensor([1.0, 0.0])
    ee = torch.randn(b, 3)
    pred_flow = target_flow.clone().requires_grad_(True)
    outputs = {
        "flow": pred_flow,
        "flow_mask_logit": (mask * 2 - 1) * big,
        "contact_logit": (contact * 2 - 1) * big,
        "align_logit": torch.full((b,), big),
        "align_logit_misaligned": torch.tensor([-big, 5.0]),  # row 1 has no partner: ignored
        "ee_next": ee.clone(),
        "mu": torch.zeros(b, cfg.z_dim),
        "var": torch.ones(b, cfg.z_dim),
    }
    batch = {"flow": target_flow, "flow_mask": mask, "contact_next": contact,
             "has_partner": torch.tensor([1.0, 0.0]), "ee_next": ee}
    losses = compute_losses(outputs, batch, cfg)
    assert set(losses) == {"flow", "flow_mask", "contact", "align", "misalign", "ee", "kl", "total"}
    assert losses["flow"].item() == 0.0
    assert losses["ee"].item() == 0.0
    assert abs(losses["kl"].item()) < 1e-6
    for k in ("flow_mask", "contact", "align", "misalign"):
        assert losses[k].item() < 1e-10, k
    assert losses["total"].item() < 1e-6
    losses["total"].backward()  # zero endpoint error: gradient must stay finite
    assert torch.isfinite(pred_flow.grad).all()
    # Flow error only counts valid pixels, and is the mean endpoint error there.
    wrong = target_flow.clone()
    wrong[:, 0] += 3.0 * (1 - mask[:, 0])  # wrong only outside the mask
    assert flow_endpoint_error(wrong, target_flow, mask).item() == 0.0
    wrong[:, 0] += 3.0 * mask[:, 0]
    wrong[:, 1] += 4.0 * mask[:, 0]
    assert math.isclose(flow_endpoint_error(wrong, target_flow, mask).item(), 5.0, rel_tol=1e-5)
    assert flow_endpoint_error(wrong, target_flow, torch.zeros_like(mask)).item() == 0.0
    # Weighted terms sum to the total; misalignment over partnered rows only.
    assert math.isclose(sum(v.item() for k, v in losses.items() if k != "total"), losses["total"].item(),
                        abs_tol=1e-6)
    none = compute_losses(outputs, dict(batch, has_partner=torch.zeros(b)), cfg)
    assert none["misalign"].item() == 0.0
    mis = compute_losses(dict(outputs, align_logit_misaligned=torch.zeros(b)), batch, cfg)["misalign"]
    assert math.isclose(mis.item(), 0.5 * math.log(2), rel_tol=1e-5)


def test_losses_without_rgb_or_poe_drop_terms():
    cfg = ModelConfig(modalities=("depth", "ft"), fusion="concat", image_size=64)
    batch = make_batch(2, 64)
    for k in ("flow", "flow_mask", "rgb"):
        del batch[k]
    losses = compute_losses(MultimodalModel(cfg)(batch), batch, cfg)
    assert set(losses) == {"contact", "align", "misalign", "ee", "total"}
    cfg = ModelConfig(modalities=("ft", "proprio"), image_size=64)
    losses = compute_losses(MultimodalModel(cfg)(batch), batch, cfg)
    assert set(losses) == {"contact", "ee", "kl", "total"}


# ---------------------------------------------------------------- overfitting
def test_overfit_tiny_batch():
    torch.manual_seed(0)
    size, b = 32, 4
    cfg = ModelConfig(image_size=size)
    model = MultimodalModel(cfg)
    batch = make_batch(b, size, seed=1)
    # A learnable flow target: one constant vector per sample inside a per-sample rectangle.
    mask = torch.zeros(b, 1, size, size)
    vectors = torch.tensor([[4.0, -2.0], [-3.0, 3.0], [2.0, 5.0], [-5.0, -1.0]])
    for i in range(b):
        mask[i, :, 4 + 2 * i: 20 + 2 * i, 6: 26 - 2 * i] = 1
    batch["flow_mask"] = mask
    batch["flow"] = vectors[:, :, None, None] * mask
    batch["contact_next"] = torch.tensor([1.0, 0.0, 1.0, 0.0])
    batch["has_partner"] = torch.tensor([1.0, 1.0, 0.0, 1.0])
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)  # 14-15x reduction over seeds 0-2
    history = []
    for _ in range(60):
        losses = compute_losses(model(batch), batch, cfg)
        opt.zero_grad()
        losses["total"].backward()
        opt.step()
        history.append(losses["total"].item())
    model.eval()
    with torch.no_grad():
        final = compute_losses(model(batch), batch, cfg)["total"].item()
    assert all(math.isfinite(h) for h in history)
    assert final < history[0] / 10, (history[0], final, history[-5:])


def test_flow_length_is_vector_norm_with_its_gradient_and_zero_gradient_at_zero():
    """The written-out flow length gives vector_norm's values and gradients (3-4 -> 5 by hand, and random
    flows), and a zero gradient, not NaN, where the flow is 0; other channel counts are refused."""
    from vtmodels.losses import flow_length

    d = torch.zeros(1, 2, 1, 2)
    d[0, 0, 0, 0], d[0, 1, 0, 0] = 3.0, 4.0
    assert flow_length(d)[0, 0, 0].tolist() == [5.0, 0.0]
    g = torch.randn(3, 2, 5, 7, generator=torch.Generator().manual_seed(0))
    g[0, :, 0, 0] = 0.0
    a, b = g.clone().requires_grad_(True), g.clone().requires_grad_(True)
    flow_length(a).sum().backward()
    torch.linalg.vector_norm(b, dim=1, keepdim=True).sum().backward()
    torch.testing.assert_close(flow_length(g), torch.linalg.vector_norm(g, dim=1, keepdim=True))
    torch.testing.assert_close(a.grad, b.grad)
    assert torch.isfinite(a.grad).all() and a.grad[0, :, 0, 0].abs().sum() == 0
    with pytest.raises(ValueError, match="2 channels"):
        flow_length(torch.zeros(1, 3, 2, 2))
