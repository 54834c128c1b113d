"""The model card (README.md) of a trained policy directory, rendered from its checkpoint.json alone."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

POLICY_TAGS = ("robotics", "reinforcement-learning", "trpo", "vision-and-touch", "peg-insertion")

_FILES = (
    ("checkpoint.json", "kind, config, encoder identity, code version, progress, latest metrics, sha256 of the files"),
    ("model.safetensors", "the policy network (actor, critic, log std)"),
    ("trpo.zip", "the sb3-contrib TRPO model (policy, critic optimizer, hyper-parameters), to resume or load"),
    ("train_state.pt", "RNG states and per-env episode counters (to resume)"),
    ("encoder/checkpoint.json", "the frozen encoder's checkpoint metadata (a copy)"),
    ("encoder/model.safetensors", "the frozen encoder's weights (a copy)"),
    ("episodes.jsonl", "one line per training episode"),
    ("eval.jsonl", "one line per periodic evaluation (deterministic and stochastic)"),
    ("training_curve.png", "reward % of the maximum and outcome shares against training episodes"),
    ("README.md", "this card"),
)


def _v(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(_v(v) for v in value)
    return str(value).replace("|", "\\|").replace("\n", " ")


def _table(rows: list[tuple[str, Any]], head: tuple[str, str] = ("", "")) -> str:
    lines = [f"| {head[0]} | {head[1]} |", "|---|---|"]
    lines += [f"| {_v(k)} | {_v(v)} |" for k, v in rows]
    return "\n".join(lines)


def _progress_text(progress: dict, code_text: str, code: dict, earlier: list[dict]) -> str:
    """Progress and code, with the training's wall time and the earlier sessions' commits of a resumed run."""
    text = f"Progress: {progress.get('updates')} updates, {progress.get('episodes')} episodes, " \
           f"{progress.get('timesteps')} steps"
    if progress.get("seconds") is not None:
        text += f", {progress['seconds']:.0f} s of training"
    if (progress.get("sessions") or 1) > 1:
        text += f" over {progress['sessions']} sessions (resumed)"
    text += f". Code: {code_text}"
    for c in earlier:
        if c != code:
            text += f"; an earlier session: git `{c.get('git_commit')}`" + (
                " (with uncommitted changes)" if c.get("git_dirty") else "")
    return text + "."


def render_policy_card(directory: str | os.PathLike, extra: dict[str, Any] | None = None) -> str:
    directory = Path(directory)
    extra = dict(extra or {})
    meta = json.loads((directory / "checkpoint.json").read_text(encoding="utf-8"))
    cfg = meta.get("policy_config") or {}
    enc = meta.get("encoder") or {}
    progress = meta.get("progress") or {}
    metrics = meta.get("metrics") or {}
    name = extra.get("name") or directory.name
    license_id = extra.get("license", "mit")
    privileged = enc.get("kind") == "privileged"
    end_to_end = enc.get("kind") == "end-to-end"
    if privileged:
        sees = ("the **privileged state** (25-d, simulator ground truth: the peg tip in the hole frame, the "
                "controller goal, the tip's pose and velocities, the mean F/T): the upper-bound baseline")
    elif end_to_end:
        sees = (f"the raw observation ({', '.join(enc.get('modalities') or [])}; {enc.get('image_size')} px) through "
                f"an encoder of the representation's architecture ({enc.get('fusion')} fusion, z of size "
                f"{enc.get('z_dim')}) that TRPO trained together with the policy, from random weights: the "
                f"paper's end-to-end baseline")
    else:
        mc = enc.get("model_config") or {}
        sees = (f"z = a **frozen** vision-and-touch encoder ({', '.join(mc.get('modalities') or [])}; "
                f"{mc.get('fusion')} fusion; z of size {mc.get('z_dim')}; {mc.get('image_size')} px images) of "
                f"each observation")
    code = meta.get("code_version") or {}
    code_text = f"vt {code.get('package', 'unknown')}" + (
        f", git `{code['git_commit']}`" + (" (with uncommitted changes)" if code.get("git_dirty") else "")
        if code.get("git_commit") else ", no git commit recorded")
    tags = list(POLICY_TAGS) + [t for t in extra.get("tags") or [] if t not in POLICY_TAGS]
    parts = [
        "---",
        f"license: {license_id}",
        "library_name: stable-baselines3",
        "tags:",
        *[f"- {t}" for t in tags],
        "---",
        "",
        f"# {name}: a TRPO peg-insertion policy ({cfg.get('peg')} peg)",
        "",
        f"A TRPO policy (sb3-contrib, MLP {cfg.get('net_arch')}, Tanh) for the simulated peg insertion of Lee et "
        f"al. (ICRA 2019) in the MuJoCo KUKA iiwa cell `vt/PegInsertion-v0`. It sees {sees}, and outputs the "
        f"displacement of the peg tip's goal, in [-1, 1]^3 times {(meta.get('action') or {}).get('max_displacement')}"
        f" m, at 20 Hz.",
        "",
        "## Use",
        "",
        "```",
        "vt eval --policy DIR --episodes 50 --json",
        "```",
        "",
        "or in Python: `vtrl.policy.load_policy(DIR).runner(env)` gives `reset(rng, info)` / `act(obs, info)` "
        "for a `PegInsertionEnv` with the same peg and image size.",
        "",
        "## Observation",
        "",
    ]
    if privileged:
        parts.append(_table([(row["name"], f"{row['size']} values, x {row['scale']:g}") for row in enc.get("layout") or []],
                            ("part", "size and scale")))
    elif end_to_end:
        parts.append(_table([("encoder", "trained with the policy (in model.safetensors, features_extractor.*)"),
                             ("ft scale", enc.get("ft_scale")), ("proprio scale", enc.get("proprio_scale"))],
                            ("", "")))
    else:
        parts.append(_table([
            ("source path", enc.get("source_path")),
            ("store reference", enc.get("reference")),
            ("checkpoint.json sha256", enc.get("checkpoint_sha256")),
            ("weights sha256", enc.get("weights_sha256")),
            ("epoch", enc.get("epoch")),
            ("dataset reference", enc.get("dataset_reference")),
            ("dataset immutable id", enc.get("dataset_immutable_id")),
        ], ("encoder", "")))
        parts += ["", "A copy of the encoder is in `encoder/` (its weights are never changed by policy training)."]
    parts += [
        "",
        "## Training",
        "",
        _table([(k, cfg.get(k)) for k in ("peg", "episodes", "seed", "envs", "max_steps", "image_size",
                                          "clearance_mm", "steps_per_update", "batch_size", "gamma", "gae_lambda",
                                          "target_kl", "learning_rate", "n_critic_updates", "cg_max_steps",
                                          "log_std_init", "reward_scale", "threads")], ("setting", "value")),
        "",
        _progress_text(progress, code_text, code, meta.get("earlier_code_versions") or []),
        "",
        "## Results",
        "",
    ]
    rows = [("recent training episodes", metrics.get("recent_episodes")),
            ("recent reward % of max", metrics.get("recent_reward_percent")),
            ("recent completion rate", metrics.get("recent_completion_rate"))]
    ev = metrics.get("eval")
    if ev:
        for mode in ("deterministic", "stochastic"):
            s = ev.get(mode) or {}
            rows.append((f"eval ({mode}) after {ev.get('episodes')} episodes: completion rate",
                         s.get("completion_rate")))
            rows.append((f"eval ({mode}): reward % of max", s.get("reward_percent_mean")))
            rows.append((f"eval ({mode}): completed / inserted / touched / failed",
                         " / ".join(str(s.get(k)) for k in ("completed", "inserted", "touched", "failed"))))
    parts += [_table(rows, ("figure", "value")), "", "![training curve](training_curve.png)", "",
              "## Files", ""]
    files = meta.get("files") or {}
    parts.append(_table([(n, t + (f" (`{files[n]}`)" if n in files else "")) for n, t in _FILES
                         if n in files or (directory / n).exists() or n == "README.md"], ("file", "content")))
    parts += ["", "## Limitations", "",
              "Trained and evaluated in simulation only; the staged reward's constants and the cell's dynamics are "
              "this project's, not the paper's robot. A policy is tied to its peg, image size and encoder.", ""]
    return "\n".join(parts)
