"""The leading indicator: how well a frozen representation says where the hole is, before any RL.

A policy on z must move the peg to the hole, so z must carry the tip's position relative to the hole. The
probe measures that on *placements the fit never saw*: ``episodes`` fresh short episodes, each its own box
placement and start pose (``episode_seeds(seed, k)``), driven by the random policy (even k) or the
heuristic (odd k) for at most ``steps`` steps, every frame's z recorded with the truth (the tip in the
hole frame, simulator ground truth: for evaluation only, never for training). The episodes are split, not
the frames: a fit on the first ``fit_share`` of the episodes, the score on the rest - frames of one
episode share a placement, so a frame split would let a probe recognise the placement instead of
reading it off z.

Two probes, each fitted on standardized z (the fit episodes' statistics):

* linear: ridge regression (a closed form; ``ridge`` on the standardized scale);
* MLP: z -> 128 -> 128 -> 3 (ReLU), Adam, the targets in cm, 10 % of the fit episodes held out for early
  stopping (seeded: the same inputs give the same figures).

Each gives, on the scored episodes, R^2 per axis (x, y, z of the hole frame; <= 0: nothing beyond the
mean), the mean absolute error per axis (mm) and the mean horizontal error ||(dx, dy)|| (mm), next to
the horizontal error of predicting the fit episodes' mean, and the horizontal error near the hole (the tip
within 20 mm of its axis, at most 20 mm above the mouth). The horizontal error is what a policy must
close with haptic search: compare it with the tolerance measured with the privileged policy and a noisy
hole position (PolicyConfig.hole_noise_mm, results/hole/README.md).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

AXES = ("x", "y", "z")


def fit_ridge(x: np.ndarray, y: np.ndarray, ridge: float = 1.0):
    """A predict(x) function: ridge regression with an intercept on x standardized with its own statistics."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    mean, std = x.mean(0), x.std(0) + 1e-6
    a = np.c_[(x - mean) / std, np.ones(len(x))]
    penalty = ridge * np.eye(a.shape[1])
    penalty[-1, -1] = 0.0  # the intercept is not shrunk
    w = np.linalg.solve(a.T @ a + penalty, a.T @ y)

    def predict(q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, np.float64)
        return np.c_[(q - mean) / std, np.ones(len(q))] @ w

    return predict


def fit_mlp(x: np.ndarray, y: np.ndarray, groups: np.ndarray, *, seed: int = 0, hidden: int = 128,
            epochs: int = 300, lr: float = 1e-3, scale: float = 0.01, patience: int = 30):
    """A predict(x) function: an MLP x -> hidden -> hidden -> y (ReLU) fitted with Adam on full batches,
    targets divided by `scale` (m -> cm), early-stopped on the groups (episodes) it holds out (10 %, at least
    one), keeping the weights of the best held-out loss."""
    import torch

    x, y, groups = np.asarray(x, np.float32), np.asarray(y, np.float32), np.asarray(groups)
    rng = np.random.default_rng(seed)
    ids = np.unique(groups)
    held = rng.choice(ids, size=max(1, len(ids) // 10), replace=False) if len(ids) > 1 else ids[:0]
    val = np.isin(groups, held)
    mean, std = x[~val].mean(0), x[~val].std(0) + 1e-6
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], hidden), torch.nn.ReLU(),
                              torch.nn.Linear(hidden, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, y.shape[1]))
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-4)
    xt = torch.from_numpy((x - mean) / std)
    yt = torch.from_numpy(y / scale)
    train, check = torch.from_numpy(~val), torch.from_numpy(val)
    best, best_state, waited = math.inf, None, 0
    for _ in range(epochs):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(net(xt[train]), yt[train])
        loss.backward()
        opt.step()
        if check.any():
            with torch.no_grad():
                v = float(torch.nn.functional.mse_loss(net(xt[check]), yt[check]))
            if v < best - 1e-6:
                best, best_state, waited = v, [p.detach().clone() for p in net.parameters()], 0
            else:
                waited += 1
                if waited >= patience:
                    break
    if best_state is not None:
        with torch.no_grad():
            for p, b in zip(net.parameters(), best_state):
                p.copy_(b)

    def predict(q: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.from_numpy((np.asarray(q, np.float32) - mean) / std)).numpy().astype(np.float64) * scale

    return predict


NEAR_M = 0.02  # "near the hole": the tip within 20 mm of the hole's axis and at most 20 mm above its mouth


def scores(pred: np.ndarray, truth: np.ndarray, baseline: np.ndarray) -> dict[str, Any]:
    """R^2 and mean absolute error (mm) per axis, mean horizontal error (mm), and the horizontal error of
    `baseline` (a constant prediction); the same horizontal error over the frames near the hole (NEAR_M),
    where the policy's last millimetres are decided (None without such frames)."""
    pred, truth = np.asarray(pred, np.float64), np.asarray(truth, np.float64)
    ss = ((truth - truth.mean(0)) ** 2).sum(0)
    r2 = 1.0 - ((pred - truth) ** 2).sum(0) / np.where(ss > 0, ss, np.nan)
    xy = np.linalg.norm((pred - truth)[:, :2], axis=1)
    near = (np.linalg.norm(truth[:, :2], axis=1) <= NEAR_M) & (truth[:, 2] <= NEAR_M)
    return {"r2": {a: round(float(v), 3) for a, v in zip(AXES, r2)},
            "mae_mm": {a: round(float(v), 2) for a, v in zip(AXES, 1e3 * np.abs(pred - truth).mean(0))},
            "xy_error_mm": round(float(1e3 * xy.mean()), 2),
            "xy_baseline_mm": round(float(1e3 * np.linalg.norm((baseline - truth)[:, :2], axis=1).mean()), 2),
            "near_frames": int(near.sum()),
            "near_xy_error_mm": round(float(1e3 * xy[near].mean()), 2) if near.any() else None}


def probe_features(z: np.ndarray, target: np.ndarray, episode: np.ndarray, *, fit_share: float = 0.7,
                   ridge: float = 1.0, seed: int = 0, mlp: bool = True) -> dict[str, Any]:
    """Linear and MLP probes of `target` (N, 3) from `z` (N, D), fitted on the first `fit_share` of the
    episodes (in the order of their ids) and scored on the others; see the module docstring."""
    z, target, episode = np.asarray(z, np.float64), np.asarray(target, np.float64), np.asarray(episode)
    if not (len(z) == len(target) == len(episode)):
        raise ValueError(f"z, target and episode must have as many rows: {len(z)}, {len(target)}, {len(episode)}")
    ids = np.unique(episode)
    if len(ids) < 4:
        raise ValueError(f"the probe needs at least 4 episodes (placements), got {len(ids)}")
    if not 0.0 < fit_share < 1.0:
        raise ValueError(f"fit_share must be in (0, 1), got {fit_share!r}")
    cut = min(max(1, int(round(fit_share * len(ids)))), len(ids) - 1)
    fit = np.isin(episode, ids[:cut])
    baseline = np.broadcast_to(target[fit].mean(0), target[~fit].shape)
    out: dict[str, Any] = {"frames": int(len(z)), "fit_frames": int(fit.sum()), "episodes": int(len(ids)),
                           "fit_episodes": int(cut), "scored_episodes": int(len(ids) - cut),
                           "linear": scores(fit_ridge(z[fit], target[fit], ridge)(z[~fit]), target[~fit], baseline)}
    if mlp:
        out["mlp"] = scores(fit_mlp(z[fit], target[fit], episode[fit], seed=seed)(z[~fit]), target[~fit], baseline)
    return out


def collect_probe_frames(features, *, episodes: int = 300, steps: int = 40, seed: int = 99, peg: str = "square",
                         cell_options: dict | None = None, progress: bool = False,
                         policy: str | Path | None = None) -> dict[str, np.ndarray]:
    """z (features(obs, info)), the tip in the hole frame (m), the episode id, the horizontal vector from the
    tip to the hole's axis in the world (m), whether the tool touched the box (truth), the tip's position
    (m, world, the proprioception) and whether the F/T detector finds contact, of every frame of `episodes`
    fresh episodes (see the module docstring). `policy`: a trained policy's directory drives every episode
    (deterministic) instead of the random and heuristic policies - the states that policy visits."""
    from tqdm import tqdm

    from vtdata.cell.env import PegInsertionEnv
    from vtdata.policies import make_policy
    from vtdata.seeding import episode_seeds

    options = {"peg": peg, "max_steps": steps, **(cell_options or {})}
    env = PegInsertionEnv(**options)
    zs, targets, ids, to_hole, contact, tips, detected = [], [], [], [], [], [], []
    from .encoded_env import ft_contact
    if policy is not None:
        from .policy import make_policy_runner
    try:
        for k in tqdm(range(episodes), desc="probe", unit="ep", disable=not progress, leave=False):
            env_seed, rng = episode_seeds(seed, k)
            obs, info = env.reset(seed=env_seed)
            if policy is None:
                driver = make_policy("heuristic" if k % 2 else "random", env.config.max_displacement)
            else:
                driver = make_policy_runner(str(policy), env)
            driver.reset(rng, info)
            if hasattr(features, "new_episode"):
                features.new_episode(rng)
            done = False
            while not done:
                zs.append(np.asarray(features(obs, info), np.float32))
                targets.append(np.asarray(info["peg_pos_in_hole"], np.float64))
                ids.append(k)
                to_hole.append(np.asarray(info["hole_pos"], np.float64)[:2] - np.asarray(obs["proprio"], np.float64)[:2])
                contact.append(bool(info.get("contact", False)))
                tips.append(np.asarray(obs["proprio"], np.float64)[:3])
                detected.append(ft_contact(obs["ft"]))
                obs, _r, terminated, truncated, info = env.step(driver.act(obs, info))
                done = terminated or truncated
    finally:
        env.close()
    return {"z": np.asarray(zs), "target": np.asarray(targets), "episode": np.asarray(ids),
            "to_hole_xy": np.asarray(to_hole).reshape(-1, 2), "contact": np.asarray(contact, bool),
            "tip": np.asarray(tips).reshape(-1, 3), "ft_contact": np.asarray(detected, bool)}


def hole_head_scores(pred_xy: np.ndarray, truth_xy: np.ndarray, target: np.ndarray,
                     contact: np.ndarray) -> dict[str, Any]:
    """The encoder's own hole estimate against the truth, no fit: the mean horizontal error (mm) of
    `pred_xy` (the hole head's offset from the tip to the hole's bottom, m) against `truth_xy` (tip to the
    hole's axis, m) over all frames, near the hole (NEAR_M, by `target`, the tip in the hole frame) and in
    contact with the box; None where no frame qualifies."""
    err = 1e3 * np.linalg.norm(np.asarray(pred_xy, np.float64) - np.asarray(truth_xy, np.float64), axis=1)
    target = np.asarray(target, np.float64)
    near = (np.linalg.norm(target[:, :2], axis=1) <= NEAR_M) & (target[:, 2] <= NEAR_M)
    contact = np.asarray(contact, bool)

    def mean(mask):
        return round(float(err[mask].mean()), 2) if mask.any() else None

    return {"frames": int(len(err)), "xy_error_mm": mean(np.ones(len(err), bool)),
            "near_frames": int(near.sum()), "near_xy_error_mm": mean(near),
            "contact_frames": int(contact.sum()), "contact_xy_error_mm": mean(contact)}


def remembered_offsets(offset: np.ndarray, tip: np.ndarray, episode: np.ndarray,
                       ft_contact: np.ndarray) -> np.ndarray:
    """The hole estimate remembered over each episode (vtrl.encoded_env.HoleMemory, as a policy with
    hole_memory sees it) for frames in order: `offset` (N, 3) the frame's own estimate (m), `tip` (N, 3) the
    tip (m, world), `episode` (N,) each frame's episode (an episode's frames contiguous), `ft_contact` (N,)."""
    from .encoded_env import HoleMemory

    memory, out, last = HoleMemory(), np.empty((len(offset), 3)), None
    for i in range(len(offset)):
        if episode[i] != last:
            memory.start(0)
            last = episode[i]
        out[i] = memory.update(0, tip[i], offset[i], not ft_contact[i])
    return out


def probe_encoder(encoder_dir: str | Path, *, episodes: int = 300, steps: int = 40, seed: int = 99,
                  peg: str = "square", fit_share: float = 0.7, ridge: float = 1.0, mlp: bool = True,
                  progress: bool = False, policy: str | Path | None = None) -> dict[str, Any]:
    """The probe of a representation checkpoint (or a policy's encoder copy): raw z, no standardization
    beyond the probe's own. An encoder with a hole head also gets that head's own estimate scored
    (``hole_head``: hole_head_scores). `policy`: the episodes are driven by that trained policy."""
    import torch

    from .encoded_env import EncoderFeatures

    torch.set_num_threads(1)
    features = EncoderFeatures(encoder_dir)
    features.normalization = None
    options = {"image_size": features.config.image_size}
    size = (features.encoder.metadata or {}).get("tactile_size")
    if "tactile" in features.modalities:
        options.update(tactile=True, tactile_size=tuple(size or (16, 16)))
    data = collect_probe_frames(features, episodes=episodes, steps=steps, seed=seed, peg=peg, cell_options=options,
                                progress=progress, policy=policy)
    result = probe_features(data["z"], data["target"], data["episode"], fit_share=fit_share, ridge=ridge, seed=seed,
                            mlp=mlp)
    model = features.encoder.model
    if getattr(model, "hole_head", None) is not None:
        from vtmodels.losses import TOUCH_SCALE_M

        with torch.no_grad():
            pred = model.hole_offset(torch.as_tensor(data["z"], dtype=torch.float32),
                                     torch.as_tensor(data["tip"], dtype=torch.float32))
        pred = pred.numpy().astype(np.float64) * TOUCH_SCALE_M
        result["hole_head"] = hole_head_scores(pred[:, :2], data["to_hole_xy"], data["target"], data["contact"])
        kept = remembered_offsets(pred, data["tip"], data["episode"], data["ft_contact"])
        result["hole_memory"] = hole_head_scores(kept[:, :2], data["to_hole_xy"], data["target"], data["contact"])
    result.update(peg=peg, seed=seed, steps=steps, z_dim=int(features.dim), modalities=list(features.modalities))
    if policy is not None:
        result["policy"] = str(policy)
    return result


def format_probe(result: dict[str, Any]) -> str:
    """A few lines for the terminal."""
    lines = [f"probe: {result['frames']} frames of {result['episodes']} placements, fitted on "
             f"{result['fit_episodes']}, scored on the {result['scored_episodes']} others"]
    for name in ("linear", "mlp"):
        if name in result:
            s = result[name]
            lines.append(f"  {name:<6} R2 x/y/z {s['r2']['x']:.2f} / {s['r2']['y']:.2f} / {s['r2']['z']:.2f}   "
                         f"error x/y/z {s['mae_mm']['x']:.1f} / {s['mae_mm']['y']:.1f} / {s['mae_mm']['z']:.1f} mm   "
                         f"horizontal {s['xy_error_mm']:.1f} mm (the mean: {s['xy_baseline_mm']:.1f}; near the hole "
                         + (f"{s['near_xy_error_mm']:.1f} mm" if s.get("near_xy_error_mm") is not None else "-")
                         + ")")
    h = result.get("hole_head")
    if h:
        def mm(v):
            return "-" if v is None else f"{v:.1f} mm"
        lines.append(f"  the encoder's hole head (no fit): horizontal {mm(h['xy_error_mm'])}, near the hole "
                     f"{mm(h['near_xy_error_mm'])} ({h['near_frames']} frames), in contact "
                     f"{mm(h['contact_xy_error_mm'])} ({h['contact_frames']} frames)")
    h = result.get("hole_memory")
    if h:
        lines.append(f"  remembered over the episode (--hole-memory): horizontal {mm(h['xy_error_mm'])}, near the "
                     f"hole {mm(h['near_xy_error_mm'])}, in contact {mm(h['contact_xy_error_mm'])}")
    return "\n".join(lines)
