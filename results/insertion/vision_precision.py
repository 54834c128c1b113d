"""How precisely can vt's image encoders say where the box is? A diagnostic for issue 12, not a stage.

The policy on z needs the hole within about 5 mm; the hindsight hole head reaches 10-15 mm on the first,
clear views of an episode. Is that the images' resolution, the encoder's architecture or the number of
placements? Here the encoders (vtmodels.encoders: the RGB and the depth encoder, concatenated, a linear
map to x, y) are trained supervised on the hole's position in the world (simulator truth: a diagnostic of
what the architecture can learn, never a representation's target) from one reset frame per box placement
(the arm at its randomized start pose), and scored on placements they never saw. Run from the repository:

    python results/insertion/vision_precision.py --out results/insertion/vision_precision.json

Every variant is seeded; the figures are the mean horizontal error (mm) on the held-out placements.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from torch import nn


def render(n: int, size: int, seed: int):
    from vtdata.cell.env import PegInsertionEnv
    from vtdata.seeding import episode_seeds

    env = PegInsertionEnv(peg="square", image_size=size, max_steps=5)
    rgb, depth, hole, tip = [], [], [], []
    try:
        for k in range(n):
            obs, info = env.reset(seed=episode_seeds(seed, k)[0])
            rgb.append(obs["rgb"])
            depth.append(obs["depth"])
            hole.append(np.asarray(info["hole_pos"], np.float64)[:2])
            tip.append(np.asarray(obs["proprio"], np.float64))
    finally:
        env.close()
    return np.stack(rgb), np.stack(depth), np.stack(hole), np.stack(tip)


class Locator(nn.Module):
    def __init__(self, keypoints: int, coords: bool, z: int = 64, proprio: bool = False):
        super().__init__()
        from vtmodels.encoders import DepthEncoder, ImageEncoder, ProprioEncoder

        self.rgb = ImageEncoder(z, keypoints=keypoints, coords=coords)
        self.depth = DepthEncoder(z, keypoints=keypoints, coords=coords)
        self.proprio = ProprioEncoder(z) if proprio else None
        self.z = z
        self.head = nn.Sequential(nn.Linear((3 if proprio else 2) * z, 128), nn.LeakyReLU(0.1), nn.Linear(128, 2)) \
            if proprio else nn.Linear(2 * z, 2)

    def forward(self, rgb, depth, proprio=None):
        parts = [self.rgb(rgb)[0][:, : self.z], self.depth(depth)[0][:, : self.z]]
        if self.proprio is not None:
            parts.append(self.proprio(proprio)[:, : self.z])
        return self.head(torch.cat(parts, 1))


def run(variant: dict, data: dict, train_n: int, epochs: int, seed: int) -> dict:
    torch.manual_seed(seed)
    rgb = torch.as_tensor(data["rgb"]).permute(0, 3, 1, 2).float() / 255.0
    depth = torch.as_tensor(data["depth"]).permute(0, 3, 1, 2).float()
    relative = variant.get("target") == "relative"  # the hole's offset from the tip, the tip given (proprio)
    goal = data["hole"] - data["tip"][:, :2] if relative else data["hole"]
    centre = goal[:train_n].mean(0)
    y = torch.as_tensor((goal - centre) * 100.0, dtype=torch.float32)  # cm
    proprio = torch.as_tensor(data["tip"], dtype=torch.float32)
    tr, te = np.arange(train_n), np.arange(data["test_from"], len(y))
    model = Locator(variant["keypoints"], variant["coords"], proprio=relative)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    for _ in range(epochs):
        model.train()
        for b in np.array_split(rng.permutation(tr), max(1, len(tr) // 64)):
            loss = ((model(rgb[b], depth[b], proprio[b]) - y[b]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        sched.step()
    model.eval()
    with torch.no_grad():
        pred = torch.cat([model(rgb[b], depth[b], proprio[b]) for b in np.array_split(te, 8)]).numpy()
        fit = torch.cat([model(rgb[b], depth[b], proprio[b]) for b in np.array_split(tr, 8)]).numpy()
    err = 10.0 * np.linalg.norm(pred - y[te].numpy(), axis=1)  # mm
    return {**variant, "train_placements": int(train_n), "epochs": epochs,
            "xy_error_mm": round(float(err.mean()), 2), "xy_error_median_mm": round(float(np.median(err)), 2),
            "train_xy_error_mm": round(float(10.0 * np.linalg.norm(fit - y[tr].numpy(), axis=1).mean()), 2),
            "mean_baseline_mm": round(float(10.0 * np.linalg.norm(y[te].numpy(), axis=1).mean()), 2),
            "seconds": round(time.perf_counter() - t0, 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--placements", type=int, default=2000, help="training placements (default 2000)")
    p.add_argument("--test", type=int, default=500, help="held-out placements (default 500)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--sizes", default="64,128")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--variants", default="", help="indices of the variants to run (default: all)")
    p.add_argument("--no-sweep", action="store_true", help="no 400-placement point")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    n = args.placements + args.test
    results = []
    for size in (int(s) for s in args.sizes.split(",")):
        t0 = time.perf_counter()
        rgb, depth, hole, tip = render(n, size, seed=4242)
        data = {"rgb": rgb, "depth": depth, "hole": hole, "tip": tip, "test_from": args.placements}
        print(f"{size} px: rendered {n} placements in {time.perf_counter() - t0:.0f} s", flush=True)
        variants = [{"keypoints": 0, "coords": False}, {"keypoints": 16, "coords": False},
                    {"keypoints": 0, "coords": True}, {"keypoints": 16, "coords": True},
                    {"keypoints": 0, "coords": False, "target": "relative"}]
        if args.variants:
            variants = [variants[int(i)] for i in args.variants.split(",")]
        for v in variants if size == 64 or args.variants else variants[:2]:
            for train_n in ((min(400, args.placements), args.placements)
                            if (size == 64 and v["keypoints"] == 0 and not v["coords"] and not args.no_sweep
                                and "target" not in v)
                            else (args.placements,)):
                r = run({**v, "image_size": size}, data, train_n, args.epochs, seed=0)
                print(json.dumps(r), flush=True)
                results.append(r)
                with open(args.out, "w") as f:
                    json.dump({"placements_test": args.test, "results": results}, f, indent=1)


if __name__ == "__main__":
    main()
