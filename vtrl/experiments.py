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
the ablation's stages, and a comparison after it shows the robustness spec's), or of the spec named by
``spec`` (``vt compare --spec``); nothing is recomputed, except with
``probe=True``: then each arm's frozen representation that no probe stage of the run probed is probed
(vtrl.probe: how much of the peg tip's position relative to the hole - what a policy must know to find the
hole - linear and MLP maps recover from z on fresh placements).

Arms that differ only in their policy seed are also summarized together (:func:`arm_groups`: mean and
spread of the completion rate), and when the run varies the privileged state's hole position error or the
box's placement range, completion against them is tabled and drawn (``sweeps.png``). When trained policies
are also evaluated on other placement ranges than their own (eval stages with ``box_range_mm``), completion
against the evaluation's range, per group of seeds, is tabled and drawn (``placement_range.png``).
"""

from __future__ import annotations

import json
import textwrap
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
    hole = ", + hole target" + (" in the world frame" if cfg.get("hole_frame") == "world" else "")
    extra = "".join(text for key, text in (("touch_weight", ", + touch target"), ("hole_weight", hole),
                                           ("image_keypoints", ", + keypoints"), ("coord_channels", ", + coords"))
                    if float(cfg.get(key) or 0) > 0)
    return f"{'+'.join(cfg.get('modalities') or [])} ({cfg.get('fusion')}, z {cfg.get('z_dim')}{extra})"


def _spec_stage_names(record: dict) -> set[str]:
    """The stages of the spec that ran last (all of them, also after `vt run --only STAGE`, when the spec can
    still be read; else the stages that run recorded)."""
    ran = {s["stage"] for s in record.get("stages") or []}
    if record.get("only") or record.get("from") or record.get("upto"):
        try:
            return {st.name for st in _load_spec(record.get("spec_path") or record["spec"]).stages}
        except Exception:  # noqa: BLE001 - the spec moved or changed: the recorded stages
            return ran
    return ran


def _load_spec(text: str | Path):
    """A spec from its file or a shipped spec's name (pipelines.run)."""
    from pipelines.run import find_spec, load_spec

    return load_spec(find_spec(str(text)))


def _probes(manifests: dict[str, dict]) -> dict[str, dict]:
    """representation stage -> the result of its probe stage (vt probe), when the run has one. A probe whose
    episodes a policy drives (a policy input) measures something else: hole_estimates lists it."""
    out = {}
    for m in manifests.values():
        stage = ((m.get("inputs") or {}).get("model") or {}).get("stage")
        if m.get("kind") == "probe" and stage and "policy" not in (m.get("inputs") or {}):
            try:
                out[stage] = json.loads(Path(m["output"]["path"]).read_text(encoding="utf-8"))
            except (OSError, ValueError, KeyError):
                continue
    return out


def hole_estimates(manifests: dict[str, dict]) -> list[dict[str, Any]]:
    """Every probe stage that scored an encoder's own hole head (vt probe on an encoder trained with
    hole_weight), in the order they ran: on the probe's random and heuristic episodes, or on the states a
    trained policy visits (a probe stage with a policy input)."""
    rows = []
    for m in sorted(manifests.values(), key=lambda m: m.get("started") or ""):
        if m.get("kind") != "probe":
            continue
        try:
            result = json.loads(Path(m["output"]["path"]).read_text(encoding="utf-8"))
        except (OSError, ValueError, KeyError):
            continue
        head = result.get("hole_head")
        if not head:
            continue
        inputs = m.get("inputs") or {}
        rows.append({"stage": m["stage"], "model_stage": (inputs.get("model") or {}).get("stage"),
                     "policy_stage": (inputs.get("policy") or {}).get("stage"), "episodes": result.get("episodes"),
                     "steps": result.get("steps"), "frames": result.get("frames"), "hole_head": head,
                     "hole_memory": result.get("hole_memory"),
                     "mlp_xy_error_mm": (result.get("mlp") or {}).get("xy_error_mm"),
                     "xy_baseline_mm": (result.get("linear") or {}).get("xy_baseline_mm")})
    return rows


def collect_arms(run_dir: str | Path, spec: str | Path | None = None) -> dict[str, Any]:
    """The numbers of every policy arm of a finished (or partly finished) run: of the stages of `spec` (a spec
    file or a shipped spec's name), by default of the spec that ran last in `run_dir` (two specs may share a
    work directory)."""
    run_dir = Path(run_dir).expanduser()
    manifests = _manifests(run_dir)
    record = run_dir / "run.json"
    last = json.loads(record.read_text(encoding="utf-8")) if record.is_file() else {}
    chosen = None
    if spec is not None:
        chosen = _load_spec(spec)
        names = {st.name for st in chosen.stages}
        manifests = {n: m for n, m in manifests.items() if n in names}
    elif last:
        names = _spec_stage_names(last)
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
    probes = _probes(manifests)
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
                       "episodes_budget": meta["policy_config"].get("episodes"),  # configured (the above: done)
                       "max_steps": meta["policy_config"]["max_steps"], "envs": meta["policy_config"]["envs"]},
            # over every session of a resumed training; the stage's own record has only its last session's
            "train_seconds": meta["progress"].get("seconds") or m.get("seconds"),
            "train_sessions": meta["progress"].get("sessions"),
            # a checkpoint from before the counter: the stage's time is its last session's only
            "train_seconds_all_sessions": meta["progress"].get("seconds") is not None,
            "earlier_code_versions": meta.get("earlier_code_versions") or [],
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
        if model_stage in probes:
            arm["probe_stage"] = probes[model_stage]
        pc = meta["policy_config"]
        arm["options"] = policy_options(pc)
        arms.append(arm)
    run = {"spec": last.get("spec"), "spec_path": last.get("spec_path"), "overrides": last.get("overrides")} \
        if last else {}
    if chosen is not None:  # the overrides are known only when the chosen spec is the one that ran last
        run = {"spec": chosen.name, "spec_path": chosen.path,
               "overrides": last.get("overrides") if last.get("spec") == chosen.name else None}
    return {"run_dir": str(run_dir), "run": run, "arms": arms, "hole_estimates": hole_estimates(manifests)}


def _condition(options: dict, stochastic: bool = False, box_range_mm: float | None = None) -> str:
    parts = ["stochastic actions"] if stochastic else []
    if box_range_mm is not None:  # the evaluation's own placement range (eval config box_range_mm)
        parts.append(_range_text(box_range_mm))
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
            "condition": _condition(result.get("options") or {}, bool(result.get("stochastic")),
                                    result.get("box_range_mm")),
            "box_range_mm": result.get("box_range_mm"),
            "pegs": list(result["pegs"]),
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


def arm_groups(arms: list[dict]) -> list[dict[str, Any]]:
    """Arms that differ only in their policy seed, together (same representation stage, options and budget):
    each group's evaluated completion rates, their mean and spread (sample standard deviation), in the order
    of the groups' first arm."""
    groups: dict[tuple, dict] = {}
    for a in arms:
        b = a["budget"]
        key = (a.get("encoder_stage") or a["representation"], json.dumps(a.get("options") or {}, sort_keys=True),
               b["max_steps"], b["envs"], b.get("episodes_budget"), a["peg"])
        g = groups.setdefault(key, {"arms": [], "representation": a["representation"],
                                    "encoder_stage": a.get("encoder_stage"), "options": a.get("options") or {},
                                    "episodes_budget": b.get("episodes_budget")})
        g["arms"].append(a)
    out = []
    for g in groups.values():
        evaluated = [a for a in g["arms"] if a.get("eval")]
        rates = [float(a["eval"]["completion_rate"]) for a in evaluated]
        shares = {k: [a["eval"][k] / max(a["eval"]["episodes"], 1) for a in evaluated] for k in ORDER}
        out.append({"stages": [a["stage"] for a in g["arms"]], "seeds": [a["seed"] for a in evaluated],
                    "representation": g["representation"], "encoder_stage": g["encoder_stage"],
                    "options": g["options"], "episodes": [a["eval"]["episodes"] for a in evaluated],
                    "episodes_budget": g["episodes_budget"],
                    "completion_rates": rates,
                    "completion_mean": float(np.mean(rates)) if rates else None,
                    "completion_std": float(np.std(rates, ddof=1)) if len(rates) > 1 else None,
                    "shares_mean": {k: float(np.mean(v)) for k, v in shares.items()} if rates else None,
                    "probe": (g["arms"][0].get("probe_stage") or None)})
    return out


# Policy options that make an arm a different experiment (not another seed of the same one), with the value
# that means "off": an arm's options are those of its policy config that differ from it.
POLICY_OPTIONS_OFF = {"hole_noise_mm": 0.0, "box_range_mm": None, "shaping": 0.0, "with_proprio": False,
                      "with_hole_estimate": False, "hole_memory": False, "without_z": False, "with_ft": False,
                      "z_components": 0, "contact_steps": False, "contact_form": "seconds",
                      "log_std_init": -0.5, "completion_credit": True, "privileged_without": []}
SWEEP_KEYS = ("hole_noise_mm", "box_range_mm")


def policy_options(policy_config: dict) -> dict[str, Any]:
    """The options of a policy config that are on (differ from POLICY_OPTIONS_OFF); a policy recorded before
    an option existed has it off. The hole noise is recorded even at 0 only when the config names it, so the
    sweep over it keeps its 0 point."""
    out = {}
    for k, off in POLICY_OPTIONS_OFF.items():
        if k not in policy_config:
            continue
        v = policy_config[k]
        if isinstance(v, tuple):
            v = list(v)
        if v != off:
            out[k] = v
    return out


def _options_text(options: dict) -> str:
    parts = []
    if options.get("shaping"):
        parts.append(f"shaping {options['shaping']:g}")
    if options.get("z_components"):
        parts.append(f"z's {options['z_components']} leading principal components")
    beside = "" if options.get("without_z") else "z + "  # without z, the parts are all the policy sees
    if options.get("with_proprio"):
        parts.append(beside + "proprioception")
    if options.get("with_hole_estimate"):
        parts.append(beside + "its hole estimate" + (" remembered over the episode" if options.get("hole_memory") else ""))
    if options.get("with_ft"):
        parts.append(beside + "the F/T window's mean")
    if options.get("contact_steps"):
        parts.append(beside + "the steps in contact so far"
                     + (" (bounded: 1 - exp(-seconds))" if options.get("contact_form") == "bounded" else ""))
    if options.get("without_z"):
        parts.append("without z itself")
    if "log_std_init" in options:
        parts.append(f"log std {options['log_std_init']:g}")
    if options.get("completion_credit") is False:
        parts.append("no completion credit")
    if options.get("privileged_without"):
        parts.append("without " + ", ".join(options["privileged_without"]))
    if options.get("hole_noise_mm"):
        parts.append(f"hole position error {options['hole_noise_mm']:g} mm")
    if "box_range_mm" in options:
        parts.append(_range_text(options["box_range_mm"]))
    return ", ".join(parts) or "default placements (120 x 240 mm)"


def _range_text(r: float) -> str:
    return "fixed box" if r == 0 else f"box within +-{r:g} mm"


DEFAULT_RANGE = 999.0  # the cell's default placements (120 x 240 mm) in the range sweeps


def eval_range_sweep(arms: list[dict], groups: list[dict]) -> list[dict[str, Any]]:
    """Completion against the evaluation's box placement range, for each group of seeds (arm_groups) whose
    policies were evaluated on other placement ranges than their training one (eval stages with
    box_range_mm): per range, each seed's completion, their mean and sample spread. The arm's headline
    evaluation is its own training range (DEFAULT_RANGE: the cell's default). Evaluations with another
    condition too (drawn actions, perturbations, other pegs) are not points."""
    by_stage = {a["stage"]: a for a in arms}
    out = []
    for g in groups:
        points: dict[float, list[float]] = {}
        for stage in g["stages"]:
            a = by_stage[stage]
            own = float(a.get("options", {}).get("box_range_mm", DEFAULT_RANGE))
            if a.get("eval"):
                points.setdefault(own, []).append(float(a["eval"]["completion_rate"]))
            for e in a.get("evaluations") or []:
                r = e.get("box_range_mm")
                if r is None or e["condition"] != _condition({}, False, r) or e["pegs"] != [a["peg"]]:
                    continue
                points.setdefault(float(r), []).append(float(e["overall"]["completion_rate"]))
        if len(points) < 2:
            continue
        budget = f" ({g['episodes_budget']:,} training episodes)" if g.get("episodes_budget") else ""
        out.append({"label": f"{g['representation']}: {_options_text(g['options'])}{budget}",
                    "stages": g["stages"],
                    "points": [{"box_range_mm": r, "completion_rates": v, "mean": float(np.mean(v)),
                                "std": float(np.std(v, ddof=1)) if len(v) > 1 else None}
                               for r, v in sorted(points.items())]})
    return out


def _sweep(groups: list[dict], key: str) -> dict[str, list[tuple[float, float, float | None]]]:
    """representation -> [(option value, mean completion, spread)] for the groups that vary `key` (the groups
    without the option give the cell's default: box range 'default' = 999, hole noise 0)."""
    varied = {g["representation"] for g in groups if key in g["options"]}
    out: dict[str, list] = {}
    for g in groups:
        if g["representation"] not in varied or g["completion_mean"] is None:
            continue
        if any(k != key for k in g["options"]):  # another option on: not a point of this sweep
            continue
        value = g["options"].get(key, 0.0 if key == "hole_noise_mm" else DEFAULT_RANGE)
        out.setdefault(g["representation"], []).append((float(value), g["completion_mean"], g["completion_std"]))
    return {k: sorted(v) for k, v in out.items()}


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _num(x, fmt="{:.1f}") -> str:
    return "-" if x is None else fmt.format(x)


def _earlier(arm: dict) -> str:
    """The commits of a resumed policy's earlier sessions, when they differ from its last one's."""
    last = arm.get("code_version") or {}
    others = [c for c in arm.get("earlier_code_versions") or [] if c != last]
    if not others:
        return ""
    return " (earlier sessions: " + ", ".join(
        f"{(c.get('git_commit') or '-')[:12]}{' with uncommitted changes' if c.get('git_dirty') else ''}"
        for c in others) + ")"


def _sessions(arm: dict) -> str:
    n = arm.get("train_sessions") or 1
    if n <= 1:
        return ""
    return f" over {n} sessions" if arm.get("train_seconds_all_sessions", True) else f" (the last of {n} sessions)"


def render_markdown(data: dict[str, Any]) -> str:
    arms = data["arms"]
    spec = data["run"].get("spec") or "?"
    lines = [f"# {spec}: policies side by side", "",
             f"From `vt compare {data['run_dir']}` (the run's own records; nothing recomputed). Each row is a "
             f"TRPO policy trained with the same budget; the evaluation runs the deterministic policy on the "
             f"same episodes for every arm.", "",
             "| arm | representation | held-out contact acc. / alignment acc. / flow EPE vs zero | probe (MLP) "
             "R^2 of tip-in-hole x / y / z, horizontal error | TRPO budget | training reward % (last 50 ep.) | eval: completed | "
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
        pr = a.get("probe_stage")
        probe_text = (" / ".join(f"{pr['mlp']['r2'][ax]:.2f}" for ax in ("x", "y", "z"))
                      + f", {pr['mlp']['xy_error_mm']:.1f} mm") if pr and "mlp" in pr else "-"
        lines.append(f"| {a['stage']} | {a['representation']} | {held} | {probe_text} | {budget} | "
                     f"{_num(a['train_last50_reward_percent'])} | {tail} |")
    if any(a.get("probe_stage") for a in arms):
        p = next(a["probe_stage"] for a in arms if a.get("probe_stage"))
        lines += ["", f"Probe (vt probe): linear (ridge) and MLP maps from z to the peg tip's position in the hole "
                      f"frame, fitted on {p['fit_episodes']} fresh episodes (placements; half random, half "
                      f"heuristic, at most {p.get('steps')} steps, seed {p.get('seed')}) and scored on the "
                      f"{p['scored_episodes']} others (R^2 <= 0: nothing beyond the mean). A policy that must "
                      f"find the hole needs x and y."]
    groups = data.get("groups") or arm_groups(arms)
    if any(len(g["seeds"]) > 1 for g in groups) or any(g.get("probe") for g in groups):
        lines += ["", "## Over policy seeds, with the probe", "",
                  "Arms that differ only in the policy seed, together: the deterministic evaluation's completion "
                  "rate per seed, mean and spread (sample standard deviation); the representation's probe (vt "
                  "probe: fresh placements, scored on placements its fit never saw): the horizontal error of "
                  "the tip's position relative to the hole, linear / MLP, next to predicting the mean.", "",
                  "| representation | options | seeds | completed per seed | mean +- spread | inserted / touched / "
                  "failed (mean share) | probe horizontal error, linear / MLP (mean) | probe R^2 x / y / z (MLP) |",
                  "|---|---|---|---|---|---|---|---|"]
        for g in groups:
            pr = g.get("probe")
            probe_err = (f"{pr['linear']['xy_error_mm']:.1f} / {pr['mlp']['xy_error_mm']:.1f} mm "
                         f"({pr['linear']['xy_baseline_mm']:.1f})") if pr and "mlp" in pr else "-"
            probe_r2 = " / ".join(f"{pr['mlp']['r2'][ax]:.2f}" for ax in ("x", "y", "z")) if pr and "mlp" in pr \
                else "-"
            sh = g.get("shares_mean") or {}
            spread = "" if g["completion_std"] is None else f" +- {100 * g['completion_std']:.0f}"
            budget = f" ({g['episodes_budget']:,} training episodes)" if g.get("episodes_budget") else ""
            lines.append(f"| {g['representation']} | {_options_text(g['options'])}{budget} | "
                         f"{', '.join(map(str, g['seeds'])) or '-'} | "
                         f"{', '.join(_pct(r) for r in g['completion_rates']) or '-'} | "
                         f"{_pct(g['completion_mean'])}{spread} | "
                         + (" / ".join(_pct(sh.get(k)) for k in ORDER[1:]) if sh else "-")
                         + f" | {probe_err} | {probe_r2} |")
    estimates = data.get("hole_estimates") or []
    if estimates:
        def mm(v):
            return "-" if v is None else f"{v:.1f}"
        lines += ["", "## The encoder's own hole estimate, on the probe's states and on a policy's", "",
                  "The hole head of an encoder trained with the hindsight hole target (no fit): its mean horizontal "
                  "error against the truth over every frame, the frames within 20 mm of the hole and the frames in "
                  "contact, on the probe's random and heuristic episodes or on the states a trained policy visits "
                  "(the probe's episodes driven by that policy); the MLP probe fitted on the same frames, and "
                  "predicting the mean, beside it. Remembered: the same estimate averaged over the episode's "
                  "frames without F/T contact so far, in the world frame (what a policy with --hole-memory "
                  "sees; probes from before it have none).", "",
                  "| probe stage | representation stage | episodes driven by | episodes x steps | hole head: all / "
                  "near the hole / in contact (mm) | remembered: all / near / in contact (mm) | MLP probe (mm) | "
                  "the mean (mm) |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in estimates:
            h, k = r["hole_head"], r.get("hole_memory")
            kept = (f"{mm(k.get('xy_error_mm'))} / {mm(k.get('near_xy_error_mm'))} / "
                    f"{mm(k.get('contact_xy_error_mm'))}") if k else "-"
            lines.append(f"| {r['stage']} | {r['model_stage'] or '-'} | "
                         f"{r['policy_stage'] or 'random and heuristic policies'} | {r['episodes']} x {r['steps']} | "
                         f"{mm(h.get('xy_error_mm'))} / {mm(h.get('near_xy_error_mm'))} / "
                         f"{mm(h.get('contact_xy_error_mm'))} | {kept} | {mm(r['mlp_xy_error_mm'])} | "
                         f"{mm(r['xy_baseline_mm'])} |")
    ranges = data["placement_range"]  # computed once, in compare
    if ranges:
        columns = sorted({p["box_range_mm"] for r in ranges for p in r["points"]})
        lines += ["", "## Completion against the evaluation's placement range", "",
                  "The same policies (trained on the placements their options name) evaluated deterministically on "
                  "boxes placed within +-R mm of the centre of the cell's range (the evaluation's seed, "
                  "placements none trained on): completion per seed, mean +- spread.", "",
                  "| policies | " + " | ".join(_range_head(v) for v in columns) + " |",
                  "|---|" + "---|" * len(columns)]
        for r in ranges:
            cells = {p["box_range_mm"]: p for p in r["points"]}
            row = []
            for v in columns:
                p = cells.get(v)
                row.append("-" if p is None else
                           f"{_pct(p['mean'])}" + ("" if p["std"] is None else f" +- {100 * p['std']:.0f}")
                           + " (" + ", ".join(_pct(x) for x in p["completion_rates"]) + ")")
            lines.append(f"| {r['label']} | " + " | ".join(row) + " |")
        lines += ["", "![completion against the evaluation's placement range](placement_range.png)"]
    for key, title in (("hole_noise_mm", "hole position error (mm, per axis)"),
                       ("box_range_mm", "box placement range (+- mm; 999: the default 120 x 240 mm)")):
        sweep = _sweep(groups, key)
        if sweep:
            lines += ["", f"Completion against the {title}: "
                      + "; ".join(f"{rep}: " + ", ".join(f"{v:g} -> {_pct(m)}" for v, m, _ in pts)
                                  for rep, pts in sweep.items()) + "."]
    if any(_sweep(groups, k) for k in ("hole_noise_mm", "box_range_mm")):
        lines += ["", "![completion against the placement range and the hole position error](sweeps.png)"]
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
                     f"{(cv.get('git_commit') or '-')[:12]}{' (uncommitted changes)' if cv.get('git_dirty') else ''}"
                     f"{_earlier(a)}; trained in {_num(a.get('train_seconds'), '{:.0f}')} s{_sessions(a)}")
    return "\n".join(lines) + "\n"


def _range_head(r: float) -> str:
    return "default (120 x 240 mm)" if r == DEFAULT_RANGE else _range_text(r)


def plot(data: dict[str, Any], out: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    arms = data["arms"]
    curves = [a for a in arms if len(a["curve"])]
    # the legend goes under the axes and the figure grows with it, so that many arms do not cover or squash the plot;
    # the line style changes every 10 curves, where the colour cycle repeats
    fig = Figure(figsize=(7.5, 4.2 + 0.13 * len(curves)), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for i, a in enumerate(curves):
        r = np.asarray(a["curve"], float)
        k = min(WINDOW, r.size)
        smooth = np.convolve(r, np.ones(k) / k, mode="valid")
        ax.plot(np.arange(k, r.size + 1), smooth, linestyle=("-", "--", ":", "-.")[i // 10 % 4],
                label=f"{a['stage']}: {a['representation']}")
    ax.set_xlabel("training episode")
    ax.set_ylabel(f"reward, % of maximum (mean of {WINDOW})")
    ax.set_title(f"{data['run'].get('spec') or ''}: TRPO training curves")
    ax.grid(alpha=0.3)
    if curves:
        fig.legend(loc="outside lower center", fontsize=6)
    buf = _png(fig)
    atomic_write(out / "training_curves.png", buf)

    groups = data.get("groups") or arm_groups(arms)
    sweeps = {k: _sweep(groups, k) for k in ("box_range_mm", "hole_noise_mm")}
    if any(sweeps.values()):
        fig = Figure(figsize=(10, 3.8), dpi=120)
        FigureCanvasAgg(fig)
        for i, (key, label) in enumerate((("box_range_mm", "box placement range, +- mm (the default: 60 x 120)"),
                                          ("hole_noise_mm", "error in the hole's position, mm per axis"))):
            ax = fig.add_subplot(1, 2, i + 1)
            for rep, pts in sweeps[key].items():
                xs = [60.0 if v == DEFAULT_RANGE else v for v, _, _ in pts]  # the default range drawn at its x half-width
                ys = [100 * m for _, m, _ in pts]
                err = [0.0 if e is None else 100 * e for _, _, e in pts]
                ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, label=rep)
            ax.set_xlabel(label, fontsize=8)
            ax.set_ylabel("completed, % of eval episodes")
            ax.set_ylim(-2, 102)
            ax.grid(alpha=0.3)
            if sweeps[key]:
                ax.legend(fontsize=7)
        fig.tight_layout()
        atomic_write(out / "sweeps.png", _png(fig))

    ranges = data["placement_range"]  # computed once, in compare
    if ranges:
        fig = Figure(figsize=(7.5, 4.2), dpi=120)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        for r in ranges:
            xs = [60.0 if p["box_range_mm"] == DEFAULT_RANGE else p["box_range_mm"] for p in r["points"]]
            ys = [100 * p["mean"] for p in r["points"]]
            err = [0.0 if p["std"] is None else 100 * p["std"] for p in r["points"]]
            ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, label=textwrap.fill(r["label"], 90))
        ax.set_xlabel("evaluation placements: box within +- mm of the range's centre (60: the default, 60 x 120)",
                      fontsize=8)
        ax.set_ylabel("completed, % of eval episodes (mean +- spread over seeds)", fontsize=8)
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="lower left")
        fig.tight_layout()
        atomic_write(out / "placement_range.png", _png(fig))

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


def compare(run_dir: str | Path, out_dir: str | Path, probe: bool = False,
            spec: str | Path | None = None) -> dict[str, Any]:
    """Write comparison.md / .json and the two plots for the run into out_dir; return the numbers.
    probe=True probes every arm's frozen encoder that no probe stage of the run probed (vtrl.probe, about a
    minute each). `spec`: tabulate that spec's stages (default: the spec that ran last in run_dir)."""
    data = collect_arms(run_dir, spec)
    if probe:
        from .probe import probe_encoder

        done: dict[str, dict] = {}
        for arm in data["arms"]:
            encoder_copy = Path(arm["policy_dir"]) / "encoder"  # the policy's copy of its frozen encoder
            if arm.get("probe_stage") or not (encoder_copy / "checkpoint.json").is_file():
                continue
            key = arm.get("encoder_weights_sha256") or str(encoder_copy)
            if key not in done:
                done[key] = probe_encoder(encoder_copy, peg=arm["peg"])
            arm["probe_stage"] = done[key]
    data["groups"] = arm_groups(data["arms"])
    data["placement_range"] = eval_range_sweep(data["arms"], data["groups"])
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
        + (["evaluations.png"] if _has_more_evaluations(data) else []) \
        + (["sweeps.png"] if (out / "sweeps.png").is_file() else []) \
        + (["placement_range.png"] if data["placement_range"] else [])
    return slim
