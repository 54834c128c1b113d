"""`vt compare RUN_DIR --out DIR`: one table and two plots for an experiment run by `vt run`.

For every train-policy stage of the run (the arms of an ablation) it collects what the run recorded:
the representation the policy sat on (its modalities, or the privileged state), the held-out figures of
that representation (its eval-repr stage, when the spec has one), the TRPO budget and the last training
episodes, and the policy's evaluations in the cell (the eval stages whose input is that policy: the one on its
own peg as trained is the arm's headline). It writes

* ``comparison.md``   - the table, the exact versions (dataset reference and content id, encoder and
  policy weights' sha256, git commit of the run) and the paper's figures to compare with;
* ``comparison.json`` - the same numbers;
* ``training_curves.png`` - reward % of the maximum against training episodes (mean of 25-episode windows),
  one line per arm;
* ``outcomes.png``    - the evaluation's outcome shares (completed / inserted / touched / failed) per arm;
* ``evaluations.png`` - when some policy is evaluated beyond its own peg as trained (other pegs: transfer;
  occlusion, pushes: robustness), every evaluation per peg, also tabled in comparison.md.

Only finished stages are read (the newest manifest of each stage), and only the stages of the spec that ran
last in the work directory (its run.json: e.g. `vt run robustness --workdir runs/ablation-modalities` reuses
the ablation's stages, and a comparison after it shows the robustness spec's); nothing is recomputed, except
with
``probe=True``: then each arm's frozen representation is also probed (:func:`probe_representation`): how
much of the peg tip's position relative to the hole - what a policy must know to find the hole - a
linear map recovers from z.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from vtdata.cell.reward import OUTCOME_LABELS
from vtdata.files import atomic_write

from .policy import _read_jsonl as read_jsonl

# The paper's simulation results (Lee et al. 2019, Fig. 9, square peg, 1.2k episodes of 500 steps).
PAPER = {"all modalities": "about 77 % completed", "vision only (rgb, depth)": "about 49 % completed",
         "haptics only (ft, proprio)": "does not find the box"}
PAPER_BY_SPEC = {  # what the paper reports for the other experiments (Lee et al. 2019, section VI)
    "transfer": "The paper (Lee et al. 2019, simulation): the triangle policy on the unseen square peg drops from "
                "92 % to 62 % completed; a new policy on the frozen triangle representation reaches 92 % on the "
                "hexagonal peg.",
    "robustness": "The paper (Lee et al. 2019): shown qualitatively - the full-model policy recovers from camera "
                  "occlusion and from pushes on the arm.",
}
ORDER = ("completed", "inserted", "touched", "failed")  # the paper's categories, best first
OUTCOME_COLOURS = {"completed": "#2a9d8f", "inserted": "#8ab17d", "touched": "#e9c46a", "failed": "#e76f51"}
WINDOW = 25


class CompareError(ValueError):
    """A run directory without the stages a comparison needs."""


def _manifests(run_dir: Path) -> dict[str, dict]:
    """stage name -> the manifest of its current output (`vt run`'s latest.json pointer)."""
    from pipelines.run import latest_manifest

    stages = run_dir / "stages"
    if not stages.is_dir():
        raise CompareError(f"{run_dir} is not a `vt run` work directory (no stages/ in it); pass the --workdir of "
                           f"a run, e.g. runs/ablation-modalities")
    found = {path.name: latest_manifest(run_dir, path.name) for path in sorted(stages.iterdir()) if path.is_dir()}
    return {name: m for name, m in found.items() if m and m.get("finished")}


def _with_copy_config(encoder: dict, policy_dir: Path) -> dict:
    """The policy's encoder identity with the full model config of its encoder copy, when it has one (older
    policies recorded only modalities, fusion, z_dim and image size)."""
    copy = policy_dir / "encoder" / "checkpoint.json"
    if encoder.get("kind") != "encoder" or not copy.is_file():
        return encoder
    return {**encoder, "model_config": json.loads(copy.read_text(encoding="utf-8")).get("model_config") or {}}


def _describe_encoder(encoder: dict) -> str:
    if encoder.get("kind") == "privileged":
        without = encoder.get("without")
        return "none (privileged state" + (f" without {', '.join(without)})" if without else ")")
    if encoder.get("kind") == "end-to-end":
        return f"end-to-end ({'+'.join(encoder.get('modalities') or [])}, trained with the policy)"
    cfg = encoder.get("model_config") or {}
    touch = ", + touch target" if float(cfg.get("touch_weight") or 0) > 0 else ""
    return f"{'+'.join(cfg.get('modalities') or [])} ({cfg.get('fusion')}, z {cfg.get('z_dim')}{touch})"


def collect_arms(run_dir: str | Path) -> dict[str, Any]:
    """The numbers of every policy arm of a finished (or partly finished) run."""
    run_dir = Path(run_dir).expanduser()
    manifests = _manifests(run_dir)
    record = run_dir / "run.json"
    if record.is_file():  # the stages of the spec that ran last here (two specs may share a work directory)
        names = {s["stage"] for s in json.loads(record.read_text(encoding="utf-8")).get("stages") or []}
        if names:
            manifests = {n: m for n, m in manifests.items() if n in names}
    policies = {n: m for n, m in manifests.items() if m.get("kind") == "train-policy"}
    if not policies:
        raise CompareError(f"{run_dir} has no finished train-policy stage yet; run the spec (vt run) first")
    evals: dict[str, list[dict]] = {}  # policy stage -> its eval stages' manifests
    for m in sorted(manifests.values(), key=lambda m: m.get("started") or ""):
        policy_stage = (m.get("inputs") or {}).get("policy", {}).get("stage") if m.get("kind") == "eval" else None
        if policy_stage:
            evals.setdefault(policy_stage, []).append(m)
    repr_evals = {m["inputs"]["model"]["stage"]: m for m in manifests.values()
                  if m.get("kind") == "eval-repr" and (m.get("inputs") or {}).get("model", {}).get("stage")}
    arms = []
    for name, m in sorted(policies.items(), key=lambda kv: kv[1]["started"]):
        policy_dir = Path(m["output"]["path"])
        meta = json.loads((policy_dir / "checkpoint.json").read_text(encoding="utf-8"))
        episodes = read_jsonl(policy_dir / "episodes.jsonl")
        model_stage = ((m.get("inputs") or {}).get("model") or {}).get("stage")
        arm: dict[str, Any] = {
            "stage": name,
            "policy_dir": str(policy_dir),
            "representation": _describe_encoder(_with_copy_config(meta["encoder"], policy_dir)),
            "modalities": (meta["encoder"].get("model_config") or {}).get("modalities"),
            "encoder_stage": model_stage,
            "encoder_weights_sha256": meta["encoder"].get("weights_sha256"),
            "dataset": {"reference": meta["encoder"].get("dataset_reference"),
                        "immutable_id": meta["encoder"].get("dataset_immutable_id")},
            "policy_weights_sha256": meta["files"].get("model.safetensors"),
            "peg": meta["peg"], "seed": meta["seed"],
            "budget": {"episodes": meta["progress"]["episodes"], "timesteps": meta["progress"]["timesteps"],
                       "updates": meta["progress"]["updates"],
                       "max_steps": meta["policy_config"]["max_steps"], "envs": meta["policy_config"]["envs"]},
            "train_seconds": m.get("seconds"),
            "train_last50_reward_percent": float(np.mean([e["reward_percent"] for e in episodes[-50:]]))
            if episodes else None,
            "train_last50_completion": float(np.mean([e["outcome"] == "completed" for e in episodes[-50:]]))
            if episodes else None,
            "curve": [float(e["reward_percent"]) for e in episodes],
            "code_version": m.get("code_version"),
        }
        arm["evaluations"] = [_evaluation(ev, meta["peg"]) for ev in evals.get(name, [])]
        plain = [e for e in arm["evaluations"] if e["condition"] == "as trained" and e["pegs"] == [meta["peg"]]]
        if plain:  # the arm's headline: its own peg, unperturbed
            e = plain[0]
            arm["eval"] = {**e["overall"], "stage": e["stage"], "seed": e["seed"]}
        rv = repr_evals.get(model_stage) if model_stage else None
        if rv is not None:
            arm["repr_eval"] = dict(rv.get("figures") or {})
        arms.append(arm)
    run = {}
    if (run_dir / "run.json").is_file():
        r = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
        run = {"spec": r.get("spec"), "spec_path": r.get("spec_path"), "overrides": r.get("overrides")}
    return {"run_dir": str(run_dir), "run": run, "arms": arms}


def _condition(options: dict) -> str:
    parts = []
    if options.get("occlude"):
        start, end = options["occlude"]
        parts.append(f"camera occluded, steps {start}-{end}")
    step = options.get("push_step")
    if step is not None and step >= 0:
        force = float(np.linalg.norm(options.get("push_force") or [0.0]))
        parts.append(f"{force:g} N push at step {step}")
    return "; ".join(parts) or "as trained"


def _evaluation(manifest: dict, trained_peg: str) -> dict[str, Any]:
    """One eval stage of a policy: its condition (perturbations), and the outcome counts per peg and over all."""
    result = json.loads(Path(manifest["output"]["path"]).read_text(encoding="utf-8"))
    keys = ("episodes", "completion_rate", "reward_percent_mean", *OUTCOME_LABELS)
    return {"stage": manifest["stage"], "seed": result.get("seed"), "trained_peg": trained_peg,
            "condition": _condition(result.get("options") or {}), "pegs": list(result["pegs"]),
            "by_peg": {peg: {k: v[k] for k in keys} for peg, v in result["pegs"].items()},
            "overall": {k: result["overall"][k] for k in keys}}


def evaluation_rows(data: dict[str, Any]) -> list[dict[str, Any]]:
    """Every (policy, eval stage, peg) of the run: the rows of the evaluations table and plot."""
    rows = []
    for a in data["arms"]:
        for e in a.get("evaluations") or []:
            for peg, counts in e["by_peg"].items():
                rows.append({"arm": a["stage"], "representation": a["representation"], "eval_stage": e["stage"],
                             "trained_peg": a["peg"], "peg": peg, "condition": e["condition"], **counts})
    return rows


def _has_more_evaluations(data: dict[str, Any]) -> bool:
    """Whether the run evaluates some policy beyond its own peg as trained (transfer, robustness)."""
    return any(len(a.get("evaluations") or []) > 1 or any(e["pegs"] != [a["peg"]] for e in a["evaluations"])
               for a in data["arms"] if a.get("evaluations"))


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _num(x, fmt="{:.1f}") -> str:
    return "-" if x is None else fmt.format(x)


def render_markdown(data: dict[str, Any]) -> str:
    arms = data["arms"]
    spec = data["run"].get("spec") or "?"
    lines = [f"# {spec}: policies side by side", "",
             f"From `vt compare {data['run_dir']}` (the run's own records; nothing recomputed). Each row is a "
             f"TRPO policy trained with the same budget; the evaluation runs the deterministic policy on the "
             f"same episodes for every arm.", "",
             "| arm | representation | held-out contact acc. / alignment acc. / flow EPE vs zero | linear probe "
             "R^2 of tip-in-hole x / y / z | TRPO budget | training reward % (last 50 ep.) | eval: completed | "
             "inserted | touched | failed | eval reward % |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for a in arms:
        rv = a.get("repr_eval") or {}
        held = "-" if not rv else (f"{_num(rv.get('contact_accuracy'), '{:.3f}')} / "
                                   f"{_num(rv.get('align_accuracy'), '{:.3f}')} / "
                                   f"{_num(rv.get('flow_epe_px'), '{:.4f}')} vs {_num(rv.get('flow_zero_epe_px'), '{:.4f}')}")
        b = a["budget"]
        budget = f"{b['episodes']} ep. x <= {b['max_steps']} steps ({b['timesteps']:,} steps)"
        ev = a.get("eval")
        if ev:
            n = ev["episodes"]
            counts = [f"{ev[k]}/{n}" for k in ORDER]
            tail = f"{counts[0]} ({_pct(ev['completion_rate'])}) | {counts[1]} | {counts[2]} | {counts[3]} | " \
                   f"{ev['reward_percent_mean']:.1f}"
        else:
            tail = "not evaluated | - | - | - | -"
        pr = a.get("probe")
        probe_text = " / ".join(f"{v:.2f}" for v in pr["r2"]) if pr else "-"
        lines.append(f"| {a['stage']} | {a['representation']} | {held} | {probe_text} | {budget} | "
                     f"{_num(a['train_last50_reward_percent'])} | {tail} |")
    if any(a.get("probe") for a in arms):
        p = next(a["probe"] for a in arms if a.get("probe"))
        lines += ["", f"Linear probe: ridge regression from z to the peg tip's position in the hole frame over "
                      f"{p['episodes']} fresh episodes (half random, half heuristic, seed {p['seed']}), fitted on "
                      f"the first {p['fit_frames']} of {p['frames']} frames, R^2 on the rest (<= 0: nothing "
                      f"beyond the mean). A policy that must find the hole needs x and y."]
    if _has_more_evaluations(data):
        lines += ["", "## Every evaluation", "",
                  "Each policy's evaluation stages, per peg: unseen pegs (transfer) and perturbations (robustness); "
                  "deterministic policy, the same seeds for every row of a stage.", "",
                  "| policy | representation | trained on | evaluated on | condition | completed | inserted | "
                  "touched | failed | reward % |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in evaluation_rows(data):
            n = r["episodes"]
            seen = "" if r["peg"] == r["trained_peg"] else " (unseen)"
            lines.append(f"| {r['arm']} | {r['representation']} | {r['trained_peg']} | {r['peg']}{seen} | "
                         f"{r['condition']} | {r['completed']}/{n} | {r['inserted']}/{n} | {r['touched']}/{n} | "
                         f"{r['failed']}/{n} | {r['reward_percent_mean']:.1f} |")
        lines += ["", "![every evaluation](evaluations.png)"]
    lines += ["", PAPER_BY_SPEC.get(spec, "The paper (Lee et al. 2019, simulation, square peg, 1.2k episodes of 500 "
                                            "steps): " + "; ".join(f"{k}: {v}" for k, v in PAPER.items()) + "."), "",
              "![training curves](training_curves.png)", "", "![outcomes](outcomes.png)", "",
              "## Exact versions", ""]
    for a in arms:
        d = a["dataset"]
        cv = a.get("code_version") or {}
        lines.append(f"- {a['stage']}: dataset {d.get('reference') or '-'} ({d.get('immutable_id') or '-'}); "
                     f"encoder weights {a.get('encoder_weights_sha256') or '-'}; policy weights "
                     f"{a['policy_weights_sha256']}; peg {a['peg']}, seed {a['seed']}; vt {cv.get('package')}, git "
                     f"{(cv.get('git_commit') or '-')[:12]}{' (uncommitted changes)' if cv.get('git_dirty') else ''}; "
                     f"trained in {_num(a.get('train_seconds'), '{:.0f}')} s")
    return "\n".join(lines) + "\n"


def plot(data: dict[str, Any], out: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    arms = data["arms"]
    fig = Figure(figsize=(7.5, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for a in arms:
        r = np.asarray(a["curve"], float)
        if r.size == 0:
            continue
        k = min(WINDOW, r.size)
        smooth = np.convolve(r, np.ones(k) / k, mode="valid")
        ax.plot(np.arange(k, r.size + 1), smooth, label=f"{a['stage']}: {a['representation']}")
    ax.set_xlabel("training episode")
    ax.set_ylabel(f"reward, % of maximum (mean of {WINDOW})")
    ax.set_title(f"{data['run'].get('spec') or ''}: TRPO training curves")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    buf = _png(fig)
    atomic_write(out / "training_curves.png", buf)

    shown = [a for a in arms if a.get("eval")]
    atomic_write(out / "outcomes.png", _outcome_bars([a["stage"] for a in shown], [a["eval"] for a in shown]))
    if _has_more_evaluations(data):
        rows = evaluation_rows(data)
        labels = [f"{r['arm']} on {r['peg']}" + ("" if r["condition"] == "as trained" else f" ({r['condition']})")
                  for r in rows]
        atomic_write(out / "evaluations.png", _outcome_bars(labels, rows))


def _outcome_bars(names: list[str], counts: list[dict]) -> bytes:
    """Horizontal stacked bars of the outcome shares (completed / inserted / touched / failed), one per name."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 1.6 + 0.35 * max(len(names), 2)), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    left = np.zeros(len(names))
    for label in ORDER:
        share = np.array([c[label] / max(c["episodes"], 1) for c in counts])
        ax.barh(names, share, left=left, color=OUTCOME_COLOURS[label], label=label)
        left += share
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of evaluation episodes")
    ax.tick_params(axis="y", labelsize=7)
    ax.invert_yaxis()
    ax.legend(ncol=4, fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0))
    fig.tight_layout()
    return _png(fig)


def _png(fig) -> bytes:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def probe_representation(encoder_dir: str | Path, *, episodes: int = 24, seed: int = 99, peg: str = "square",
                         max_steps: int = 150, ridge: float = 1.0, tactile_size=None) -> dict[str, Any]:
    """Linear probe: ridge regression from z to the peg tip's position in the hole frame (m).

    `episodes` episodes in the cell (even: random policy, odd: heuristic; seeds from ``episode_seeds(seed,
    k)``), z standardized with the first 70 % of the frames, fitted on them, scored on the last 30 %
    (later episodes): R^2 and mean absolute error (mm) per axis. R^2 <= 0 means z says nothing about that
    axis beyond its mean.
    """
    import torch

    from vtdata.cell.env import PegInsertionEnv
    from vtdata.policies import make_policy
    from vtdata.seeding import episode_seeds

    from .encoded_env import EncoderFeatures

    torch.set_num_threads(1)
    features = EncoderFeatures(encoder_dir)
    features.normalization = None
    options = {"peg": peg, "image_size": features.config.image_size, "max_steps": max_steps}
    size = (features.encoder.metadata or {}).get("tactile_size")
    if "tactile" in features.modalities:
        options.update(tactile=True, tactile_size=tuple(size or tactile_size or (16, 16)))
    env = PegInsertionEnv(**options)
    zs, targets = [], []
    try:
        for k in range(episodes):
            env_seed, rng = episode_seeds(seed, k)
            obs, info = env.reset(seed=env_seed)
            policy = make_policy("heuristic" if k % 2 else "random", env.config.max_displacement)
            policy.reset(rng, info)
            done = False
            while not done:
                zs.append(features(obs))
                targets.append(np.asarray(info["peg_pos_in_hole"], np.float64))
                obs, _r, terminated, truncated, info = env.step(policy.act(obs, info))
                done = terminated or truncated
    finally:
        env.close()
    z, y = np.asarray(zs, np.float64), np.asarray(targets)
    r2, mae, cut = linear_probe(z, y, ridge)
    return {"r2": [round(float(v), 3) for v in r2], "mae_mm": [round(float(v), 1) for v in 1e3 * mae],
            "frames": int(len(z)), "fit_frames": cut, "episodes": episodes, "seed": seed}


def linear_probe(z: np.ndarray, y: np.ndarray, ridge: float = 1.0, fit_share: float = 0.7):
    """(R^2 per target column, mean absolute error per column, rows fitted) of a ridge regression from z to
    y fitted on the first fit_share of the rows (z standardized with their statistics), scored on the rest."""
    z, y = np.asarray(z, np.float64), np.asarray(y, np.float64)
    cut = int(fit_share * len(z))
    mean, std = z[:cut].mean(0), z[:cut].std(0) + 1e-6
    a = np.c_[(z - mean) / std, np.ones(len(z))]
    w = np.linalg.solve(a[:cut].T @ a[:cut] + ridge * np.eye(a.shape[1]), a[:cut].T @ y[:cut])
    pred, truth = a[cut:] @ w, y[cut:]
    r2 = 1.0 - ((pred - truth) ** 2).sum(0) / ((truth - truth.mean(0)) ** 2).sum(0)
    return r2, np.abs(pred - truth).mean(0), cut


def compare(run_dir: str | Path, out_dir: str | Path, probe: bool = False) -> dict[str, Any]:
    """Write comparison.md / .json and the two plots for the run into out_dir; return the numbers.
    probe=True adds :func:`probe_representation` of every arm's frozen encoder (about 20 s each)."""
    data = collect_arms(run_dir)
    if probe:
        for arm in data["arms"]:
            encoder_copy = Path(arm["policy_dir"]) / "encoder"  # the policy's copy of its frozen encoder
            if (encoder_copy / "checkpoint.json").is_file():
                arm["probe"] = probe_representation(encoder_copy, peg=arm["peg"])
    from vtdata.provenance import REPOSITORY, code_version, portable_path, require_committed

    out = Path(out_dir).expanduser()
    if out.resolve().is_relative_to(REPOSITORY / "results"):  # results the repository keeps: committed code only
        versions = {a["stage"]: a.get("code_version") or {} for a in data["arms"]}
        require_committed(f"vt compare into {portable_path(out)}", {"vt compare": code_version(), **versions})
    # the records name paths as any machine reads them (no absolute paths of this one)
    here = data["run_dir"]
    run_dir = portable_path(here)
    data = {**data, "run_dir": run_dir, "code_version": code_version(),
            "arms": [{**a, "policy_dir": portable_path(a["policy_dir"], within=here, within_label=run_dir)}
                     for a in data["arms"]]}
    out.mkdir(parents=True, exist_ok=True)
    plot(data, out)
    slim = {**data, "arms": [{k: v for k, v in a.items() if k != "curve"} for a in data["arms"]]}
    atomic_write(out / "comparison.json", (json.dumps(slim, indent=2) + "\n").encode("utf-8"))
    atomic_write(out / "comparison.md", render_markdown(data).encode("utf-8"))
    slim["files"] = ["comparison.md", "comparison.json", "training_curves.png", "outcomes.png"] \
        + (["evaluations.png"] if _has_more_evaluations(data) else [])
    return slim
