# The pads figure (results/tactile/pads.png): python results/tactile/make_pads_figure.py (from the repo root)
import vtdata, numpy as np
from vtdata.cell.env import PegInsertionEnv
from vtdata.policies import make_policy
from vtdata.seeding import episode_seeds
from matplotlib.figure import Figure
from matplotlib.backends.backend_agg import FigureCanvasAgg
env = PegInsertionEnv(peg="square", image_size=64, tactile=True, tactile_size=(16, 16), max_steps=250)
seed, rng = episode_seeds(0, 1)
obs, info = env.reset(seed=seed)
pol = make_policy("heuristic", env.config.max_displacement); pol.reset(rng, info)
frames = []
done = False
while not done:
    a = pol.act(obs, info)
    obs, r, term, trunc, info = env.step(a); done = term or trunc
    frames.append((info["step"], info["outcome"], obs["tactile"].copy(), obs["ft"][-8:].mean(0)[:3].copy(), obs["rgb"].copy()))
touching = [f for f in frames if np.linalg.norm(f[3]) > 3.0]
inserted = [f for f in touching if f[1] in ("inserted", "completed")]
strongest = max(touching, key=lambda f: np.abs(f[2][:, 0]).sum())
pick = [touching[0], strongest, inserted[len(inserted) // 2] if inserted else touching[-1]]
fig = Figure(figsize=(9, 7.2), dpi=110); FigureCanvasAgg(fig)
for row, (step, outcome, t, f, rgb) in enumerate(pick):
    ax = fig.add_subplot(3, 3, 3 * row + 1); ax.imshow(rgb); ax.set_axis_off()
    ax.set_title(f"step {step}, {outcome}\nF/T force ({f[0]:.0f}, {f[1]:.0f}, {f[2]:.0f}) N", fontsize=8)
    vmax = max(np.abs(t[:, 0]).max(), 1e-3)
    for k, name in enumerate(("left", "right")):
        ax = fig.add_subplot(3, 3, 3 * row + 2 + k)
        im = ax.imshow(t[k, 0], cmap="magma", vmin=0, vmax=vmax, origin="lower")
        ax.set_title(f"{name} pad, normal force (sum {t[k, 0].sum():.0f} N)", fontsize=8)
        ax.set_xticks([]); ax.set_yticks([])
        fig.colorbar(im, ax=ax, fraction=0.046)
fig.suptitle("Tactile pads (16 x 16 taxels each, normal channel) during a heuristic insertion, square peg", fontsize=9)
fig.tight_layout()
fig.savefig("results/tactile/pads.png")
print(len(frames), len(touching), [p[0] for p in pick], frames[-1][1])
