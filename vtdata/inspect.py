"""`inspect_dataset`: a human-readable look at a vt dataset, written into a folder.

- summary.md: episodes, frames, episodes per peg and policy, outcomes (truth.outcome at each episode's
  last frame) per policy, contact rates and label agreement, label parameters, the validation table.
- frames.png: a few frames (one row each): RGB, depth (m), the flow label (colour = direction,
  brightness = magnitude, with arrows) over the image, and the flow mask.
- ft_traces.png: 2-3 episodes: |F| of the F/T windows over time, with the contact thresholds, the
  heuristic label.contact_next and the simulator's truth.contact_next shaded.
- outcomes.png: episode outcomes (failed / touched / inserted / completed) by policy.

Matplotlib with the Agg backend; nothing is shown on screen.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from vtdata import schema
from vtdata.cell.reward import OUTCOME_LABELS
from vtdata.cell.shapes import PEG_SHAPES
from vtdata.validate import Report, decode_rgb, format_report, iter_episodes, validate_dataset

__all__ = ["inspect_dataset", "SUMMARY", "FRAMES", "FT_TRACES", "OUTCOMES"]

SUMMARY, FRAMES, FT_TRACES, OUTCOMES = "summary.md", "frames.png", "ft_traces.png", "outcomes.png"
MAX_EPISODE_ROWS = 50
POLICY_NAMES = {v: k for k, v in schema.POLICY_IDS.items()}
TASK_TO_PEG = {schema.task_sentence(p): p for p in PEG_SHAPES}
_COLUMNS = [schema.FORCE_TORQUE, schema.CONTACT_NEXT, schema.TRUTH_CONTACT_NEXT, schema.TRUTH_OUTCOME,
            schema.POLICY, schema.SUCCESS, "frame_index", "episode_index", "index"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def inspect_dataset(path, out_dir, *, report: Report | None = None, n_frames: int = 4, n_traces: int = 3) -> dict:
    """Write summary.md, frames.png, ft_traces.png and outcomes.png into out_dir (created if needed).

    Returns {"files": {name: path}, "episodes", "frames", "pegs", "policies", "outcomes",
    "outcomes_by_policy", "contact", "labels", "validation"}. `report`: a validate_dataset report
    of the same dataset, to avoid running the checks again. A folder that is not a readable
    LeRobot dataset raises vtdata.merge.DatasetError (a ValueError).
    """
    from vtdata.merge import DatasetError, column_to_numpy, read_episodes, read_info

    root = Path(path)
    info = read_info(root)
    rows = read_episodes(root).to_pylist()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if report is None:
        report = validate_dataset(root)

    episodes, skipped = [], []
    for ep in iter_episodes(root, info, rows, columns=_COLUMNS):
        if ep.error is not None or ep.table.num_rows == 0:
            skipped.append(ep.index)
            continue
        t = ep.table
        n = t.num_rows

        def col(name, default=None):
            return column_to_numpy(t.column(name)) if name in t.column_names else default

        outcome = col(schema.TRUTH_OUTCOME)
        success = col(schema.SUCCESS)
        if outcome is not None and success is not None and success.any():
            # datasets collected before truth.outcome was recorded after the transition never read "completed"
            outcome = np.maximum(outcome, OUTCOME_LABELS.index("completed"))
        policy = col(schema.POLICY)
        tasks = list(ep.row.get("tasks") or [])
        episodes.append({
            "episode": ep.index, "frames": n, "row": ep.row,
            "peg": TASK_TO_PEG.get(tasks[0], tasks[0]) if tasks else "?",
            "policy": POLICY_NAMES.get(int(policy[0]), str(int(policy[0]))) if policy is not None else "?",
            "outcome": OUTCOME_LABELS[int(outcome[-1])] if outcome is not None and 0 <= int(outcome[-1]) < len(
                OUTCOME_LABELS) else "?",
            "label": col(schema.CONTACT_NEXT, np.zeros(n, bool)).astype(bool),
            "truth": col(schema.TRUTH_CONTACT_NEXT, np.zeros(n, bool)).astype(bool),
            "ft": col(schema.FORCE_TORQUE, np.zeros(n * 32 * 6, np.float32)).reshape(n, -1, 6),
        })
    if not episodes:
        raise DatasetError(f"{root}: no episode's data could be read; see `vt validate {root}`")

    numbers = _numbers(info, episodes, skipped)
    files = {"summary": out / SUMMARY, "frames": out / FRAMES, "ft_traces": out / FT_TRACES,
             "outcomes": out / OUTCOMES}
    frames_note = _plot_frames(root, info, episodes, files["frames"], n_frames)
    _plot_traces(info, episodes, files["ft_traces"], n_traces)
    _plot_outcomes(numbers, files["outcomes"])
    files["summary"].write_text(_summary_md(root, info, numbers, report, frames_note, episodes), encoding="utf-8")
    return {"path": str(root), "out_dir": str(out), "files": {k: str(v) for k, v in files.items()},
            **{k: v for k, v in numbers.items()}, "validation": report.to_dict()}


# --- numbers ---------------------------------------------------------------------------------
def _numbers(info: dict, episodes: list[dict], skipped: list[int]) -> dict[str, Any]:
    from vtdata.labels import agreement

    pegs = _count(e["peg"] for e in episodes)
    policies = _count(e["policy"] for e in episodes)
    outcomes = {o: 0 for o in OUTCOME_LABELS}
    by_policy: dict[str, dict[str, int]] = {}
    for e in episodes:
        outcomes[e["outcome"]] = outcomes.get(e["outcome"], 0) + 1
        by_policy.setdefault(e["policy"], {o: 0 for o in OUTCOME_LABELS})
        by_policy[e["policy"]][e["outcome"]] = by_policy[e["policy"]].get(e["outcome"], 0) + 1
    label = np.concatenate([e["label"] for e in episodes])
    truth = np.concatenate([e["truth"] for e in episodes])
    a = agreement(label, truth)
    contact = {
        "label_rate": float(label.mean()), "truth_rate": float(truth.mean()),
        "label_frames": int(label.sum()), "truth_frames": int(truth.sum()),
        "episodes_with_truth_contact": sum(bool(e["truth"].any()) for e in episodes),
        "accuracy": a["accuracy"], "f1": a["f1"], "precision": a["precision"], "recall": a["recall"],
    }
    vt = info.get("vt") or {}
    return {
        "episodes": len(episodes), "frames": int(sum(e["frames"] for e in episodes)),
        "episodes_in_metadata": info.get("total_episodes"), "skipped_episodes": skipped,
        "pegs": pegs, "policies": policies, "pegs_by_policy": _cross(episodes, "peg", "policy"),
        "outcomes": outcomes, "outcomes_by_policy": by_policy, "contact": contact,
        "labels": vt.get("labels") or {}, "image_size": _image_size(info), "fps": info.get("fps"),
    }


def _count(values) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return out


def _cross(episodes, a: str, b: str) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for e in episodes:
        out.setdefault(e[a], {})
        out[e[a]][e[b]] = out[e[a]].get(e[b], 0) + 1
    return out


def _image_size(info: dict) -> int | None:
    try:
        return int(info["features"][schema.RGB]["shape"][0])
    except (KeyError, IndexError, TypeError, ValueError):
        return None


# --- summary.md ------------------------------------------------------------------------------
def _md_table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _summary_md(root: Path, info: dict, n: dict, report: Report, frames_note: str, episodes: list[dict]) -> str:
    vt = info.get("vt") or {}
    code = vt.get("code_version") or {}
    cfg = vt.get("config") or {}
    policies = sorted(n["policies"], key=lambda p: schema.POLICY_IDS.get(p, 99))
    parts = [f"# vt dataset: {root.name}", "",
             f"`{root}`", "",
             f"- **{n['episodes']} episodes, {n['frames']} frames** at {n['fps']} fps "
             f"({n['frames'] / max(n['episodes'], 1):.1f} frames per episode), images {n['image_size']} px, "
             f"LeRobot {info.get('codebase_version')}",
             f"- collected by `{vt.get('generator', '?')}`, policy `{cfg.get('policy', '?')}`, seed "
             f"{cfg.get('seed', '?')}, max {cfg.get('max_steps', '?')} steps; code "
             f"{code.get('package', '?') if isinstance(code, dict) else code} "
             f"(git {str(code.get('git_commit', '?'))[:10] if isinstance(code, dict) else '?'}"
             f"{', dirty' if isinstance(code, dict) and code.get('git_dirty') else ''})"]
    if n["skipped_episodes"]:
        parts.append(f"- **{len(n['skipped_episodes'])} episode(s) could not be read** and are left out: "
                     f"{n['skipped_episodes'][:10]}")
    parts += ["", "## Episodes per peg and policy", "",
              _md_table(["peg"] + policies + ["total"],
                        [[peg] + [n["pegs_by_policy"][peg].get(p, 0) for p in policies] + [n["pegs"][peg]]
                         for peg in sorted(n["pegs"])]
                        + [["**total**"] + [n["policies"][p] for p in policies] + [n["episodes"]]]),
              "", "## Outcomes (truth.outcome at the last frame of each episode)", "",
              _md_table(["outcome"] + policies + ["total"],
                        [[o] + [n["outcomes_by_policy"][p].get(o, 0) for p in policies] + [n["outcomes"].get(o, 0)]
                         for o in OUTCOME_LABELS]),
              "", "failed: never touched the box; touched: touched it, never entered the hole; inserted: "
                  "entered the hole, did not reach the bottom; completed: reached the bottom.",
              ]
    c = n["contact"]
    parts += ["", "## Contact", "",
              f"- frames with contact in the next cycle: heuristic label {c['label_frames']} "
              f"({c['label_rate']:.1%}), simulator truth {c['truth_frames']} ({c['truth_rate']:.1%}); "
              f"{c['episodes_with_truth_contact']} of {n['episodes']} episodes touch the box",
              f"- label vs truth: accuracy {c['accuracy']:.3f}, precision {c['precision']:.3f}, recall "
              f"{c['recall']:.3f}, F1 {c['f1']:.3f}"
              + (" (no contact at all: the agreement is trivial)" if c["truth_frames"] == 0 else "")]
    labels = n["labels"]
    contact = labels.get("contact") or {}
    align = labels.get("alignment") or {}
    parts += ["", "## Label parameters", "",
              _md_table(["label", "parameters", "meaning"], [
                  [schema.FLOW, "-", "optical flow t -> t+1 from the simulator's kinematics (pixels; "
                                     "columns right, rows down), with " + schema.FLOW_MASK],
                  [schema.CONTACT_NEXT, ", ".join(f"{k} {v}" for k, v in contact.items()) or "?",
                   "hysteresis on the smoothed |F| (N) of the next F/T window"],
                  [schema.PARTNER, ", ".join(f"{k} {v}" for k, v in align.items()) or "?",
                   "a frame min_shift..max_shift steps away in the same episode (time-misaligned pair)"],
              ])]
    parts += ["", "## Validation", "", f"Result: **{'OK' if report.ok else 'FAILED'}**"
              + (f" (failed: {', '.join(x.name for x in report.failed)})" if not report.ok else "")
              + (f" (warnings: {', '.join(x.name for x in report.warnings)})" if report.warnings else ""), "",
              _md_table(["check", "status", "detail"],
                        [[x.name, f"**{x.status.upper()}**" if x.status == "fail" else x.status, x.detail]
                         for x in report.checks]),
              "", "As `vt validate` prints it:", "", "```", format_report(report), "```"]
    parts += ["", "## Figures", "",
              f"- [{FRAMES}]({FRAMES}): {frames_note}",
              f"- [{FT_TRACES}]({FT_TRACES}): |F| of the F/T windows over time with the contact thresholds; "
              f"shaded: simulator truth (orange) and the heuristic label (blue band at the top) of contact during "
              f"each transition",
              f"- [{OUTCOMES}]({OUTCOMES}): episode outcomes by policy", ""]
    per_ep = [[e["episode"], e["peg"], e["policy"], e["frames"], e["outcome"], int(e["truth"].sum()),
               int(e["label"].sum())] for e in episodes[:MAX_EPISODE_ROWS]]
    more = f" (the first {MAX_EPISODE_ROWS} of {len(episodes)})" if len(episodes) > MAX_EPISODE_ROWS else ""
    parts += [f"## Episodes{more}", "", _md_table(["episode", "peg", "policy", "frames", "outcome",
                                                   "truth contact frames", "label contact frames"], per_ep), ""]
    return "\n".join(parts)


# --- frames.png ------------------------------------------------------------------------------
def decode_depth(root: Path, info: dict, row: dict) -> np.ndarray:
    """(T, H, W) float32 metres: an episode's depth video (the older vt layout) decoded with PyAV and
    lerobot's dequantization."""
    import av
    from lerobot.datasets.depth_utils import dequantize_depth

    key = schema.LEGACY_DEPTH
    spec = (info["features"].get(key) or {}).get("info") or {}
    rel = info["video_path"].format(video_key=key, chunk_index=row[f"videos/{key}/chunk_index"],
                                    file_index=row[f"videos/{key}/file_index"])
    pix_fmt = spec.get("video.pix_fmt", "gray12le")
    frames = []
    with av.open(str(Path(root) / rel)) as container:
        for frame in container.decode(video=0):
            codes = frame.to_ndarray(format=pix_fmt)
            frames.append(dequantize_depth(codes, depth_min=spec.get("video.depth_min", 0.01),
                                           depth_max=spec.get("video.depth_max", 10.0),
                                           shift=spec.get("video.shift", 3.5), use_log=spec.get("video.use_log", True),
                                           output_unit="m", output_tensor=False).reshape(codes.shape[:2]))
            if len(frames) >= int(row["length"]):
                break
    return np.stack(frames).astype(np.float32)


def _flow_rgb(flow: np.ndarray, valid: np.ndarray, gray: np.ndarray, vmax: float) -> np.ndarray:
    """Flow as colour over the dimmed image: hue = direction, brightness = magnitude (vmax = full)."""
    from matplotlib.colors import hsv_to_rgb

    du, dv = flow[..., 0], flow[..., 1]
    mag = np.hypot(du, dv)
    hue = (np.arctan2(-dv, du) / (2 * np.pi)) % 1.0  # counter-clockwise from "right", as on screen
    value = 0.35 + 0.65 * np.clip(mag / max(vmax, 1e-9), 0, 1)
    colour = hsv_to_rgb(np.stack([hue, np.ones_like(hue), value], axis=-1))
    base = np.repeat((0.25 + 0.45 * gray)[..., None], 3, axis=-1)
    moving = (mag > 0) & valid
    base[moving] = colour[moving]
    return base


def _colour_wheel(ax) -> None:
    from matplotlib.colors import hsv_to_rgb

    s = 64
    y, x = np.mgrid[-1:1:s * 1j, -1:1:s * 1j]
    r = np.hypot(x, y)
    hue = (np.arctan2(-y, x) / (2 * np.pi)) % 1.0  # image rows grow downwards: -y is "up"
    img = hsv_to_rgb(np.stack([hue, np.ones_like(hue), 0.35 + 0.65 * np.clip(r, 0, 1)], axis=-1))
    img = np.concatenate([img, (r <= 1)[..., None].astype(float)], axis=-1)
    ax.imshow(img)
    ax.set_axis_off()
    ax.text(0.5, -0.08, "direction", transform=ax.transAxes, ha="center", va="top", fontsize=7, color="white")


def _pick_frames(root: Path, info: dict, episodes: list[dict], n_frames: int) -> list[tuple]:
    """Up to n_frames (episode, t, flow, valid, depth or None): episodes spread evenly, each at its frame with
    the most flow; depth (m) from the observation.depth column (None in the older layout's depth video)."""
    from vtdata.merge import column_to_numpy

    size = _image_size(info)
    if size is None or not episodes:
        return []
    picks = sorted({int(i) for i in np.linspace(0, len(episodes) - 1, min(n_frames, len(episodes))).round()})
    chosen = {episodes[i]["episode"]: episodes[i] for i in picks}
    rows = [e["row"] for e in episodes]
    out = []
    columns = [schema.FLOW, schema.FLOW_MASK] + ([schema.DEPTH] if schema.DEPTH in info["features"] else [])
    for ep in iter_episodes(root, info, rows, columns=columns, only=set(chosen)):
        if ep.error is not None or schema.FLOW not in ep.table.column_names:
            continue
        n = ep.table.num_rows
        flow = column_to_numpy(ep.table.column(schema.FLOW)).reshape(n, size, size, 2)
        valid = column_to_numpy(ep.table.column(schema.FLOW_MASK)).reshape(n, size, size) == 1
        motion = (np.hypot(flow[..., 0], flow[..., 1]) * valid).sum(axis=(1, 2))
        t = int(np.argmax(motion[:-1])) if n > 1 else 0
        depth = None
        if schema.DEPTH in ep.table.column_names:
            depth = column_to_numpy(ep.table.column(schema.DEPTH)).reshape(n, size, size)[t].astype(np.float32)
        out.append((chosen[ep.index], t, flow[t].copy(), valid[t].copy(), depth))
    return out


def _plot_frames(root: Path, info: dict, episodes: list[dict], path: Path, n_frames: int) -> str:
    plt = _plt()
    picks = _pick_frames(root, info, episodes, n_frames)
    if not picks:
        fig, ax = plt.subplots(figsize=(6, 2))
        ax.text(0.5, 0.5, "no frame with a readable flow label", ha="center", va="center")
        ax.set_axis_off()
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return "no frame could be shown"
    rows = len(picks)
    fig, axes = plt.subplots(rows, 4, figsize=(13, 3.2 * rows + 0.6), squeeze=False,
                             gridspec_kw={"wspace": 0.25, "hspace": 0.35})
    vmax = max(float(np.hypot(f[..., 0], f[..., 1]).max()) for _, _, f, _, _ in picks) or 1.0
    for r, (e, t, flow, valid, depth) in enumerate(picks):
        try:
            rgb = decode_rgb(root, info, e["row"], frames=t + 1)[t]
        except Exception:
            rgb = np.zeros(flow.shape[:2] + (3,), np.uint8)
        if depth is None:
            try:
                depth = decode_depth(root, info, e["row"])[t]
            except Exception:
                depth = np.full(flow.shape[:2], np.nan, np.float32)
        gray = (rgb.astype(np.float64) @ np.array([0.299, 0.587, 0.114])) / 255.0
        size = flow.shape[0]
        mag = np.hypot(flow[..., 0], flow[..., 1])
        label = f"episode {e['episode']} ({e['peg']}, {e['policy']}), frame {t}"
        ax = axes[r, 0]
        ax.imshow(rgb)
        ax.set_title(f"{label}\nRGB", fontsize=9)
        ax = axes[r, 1]
        finite = depth[np.isfinite(depth)]
        near = finite[finite < 2.99]
        lo, hi = (float(near.min()), float(near.max())) if near.size else (0.0, 3.0)
        im = ax.imshow(depth, cmap="viridis_r", vmin=lo, vmax=max(hi, lo + 1e-3))
        cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
        cb.set_label("depth (m)", fontsize=8)
        cb.ax.tick_params(labelsize=7)
        ax.set_title("depth (m), near = yellow", fontsize=9)
        ax = axes[r, 2]
        ax.imshow(_flow_rgb(flow, valid, gray, vmax))
        step = max(1, size // 10)
        yy, xx = np.mgrid[step // 2:size:step, step // 2:size:step]
        # An arrow wherever the flow is nonzero somewhere in its grid cell, using the cell's strongest pixel.
        us, vs, xs, ys = [], [], [], []
        for y0, x0 in zip(yy.ravel(), xx.ravel()):
            cell = mag[y0 - step // 2:y0 - step // 2 + step, x0 - step // 2:x0 - step // 2 + step] * \
                valid[y0 - step // 2:y0 - step // 2 + step, x0 - step // 2:x0 - step // 2 + step]
            if cell.size and cell.max() > 0:
                dy, dx = np.unravel_index(np.argmax(cell), cell.shape)
                py, px = y0 - step // 2 + dy, x0 - step // 2 + dx
                xs.append(px)  # imshow puts pixel (row, col) at (x = col, y = row)
                ys.append(py)
                us.append(flow[py, px, 0])
                vs.append(flow[py, px, 1])
        gain = _nice_gain(size / 5 / vmax)
        if xs:
            ax.quiver(xs, ys, np.array(us) * gain, np.array(vs) * gain, angles="xy", scale_units="xy", scale=1,
                      color="white", width=0.008, headwidth=3.5, headlength=4, edgecolor="black", linewidth=0.4)
        ax.set_xlim(-0.5, size - 0.5)
        ax.set_ylim(size - 0.5, -0.5)
        ax.set_title(f"flow to frame {t + 1}: max {mag.max():.2f} px\n(arrows x{gain:g}; colour = direction)",
                     fontsize=9)
        if r == 0:
            inset = ax.inset_axes([0.76, 0.70, 0.23, 0.23])
            _colour_wheel(inset)
        ax = axes[r, 3]
        overlay = np.repeat((0.2 + 0.6 * gray)[..., None], 3, axis=-1)
        overlay[~valid] = [0.9, 0.1, 0.1]
        ax.imshow(overlay)
        ax.set_title(f"flow mask: red = no label\n({int((~valid).sum())} of {valid.size} px)", fontsize=9)
        for a in axes[r]:
            a.set_xticks([])
            a.set_yticks([])
    fig.suptitle(f"{root.name}: frames with the most flow (t -> t+1), one episode per row", fontsize=11)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return (f"{rows} frame(s): RGB, depth, the flow label over the image (colour = direction, arrows "
            f"magnified), the flow mask")


def _nice_gain(x: float) -> float:
    """The largest of 1, 2, 5, 10, 20, 50, ... that is <= x (1 when x < 1)."""
    if not math.isfinite(x) or x < 1:
        return 1.0
    p = 10 ** math.floor(math.log10(x))
    return float(max(m * p for m in (1, 2, 5) if m * p <= x))


# --- ft_traces.png ----------------------------------------------------------------------------
def _pick_trace_episodes(episodes: list[dict], n: int) -> list[dict]:
    ranked = sorted(episodes, key=lambda e: (-int(e["truth"].sum()), -int(e["label"].sum()), e["episode"]))
    touching = [e for e in ranked if e["truth"].any() or e["label"].any()][:n]
    rest = [e for e in episodes if e not in touching]
    if len(touching) < n and rest:
        idx = sorted({int(i) for i in np.linspace(0, len(rest) - 1, min(n - len(touching), len(rest))).round()})
        touching += [rest[i] for i in idx]
    return sorted(touching[:n], key=lambda e: e["episode"])


def _plot_traces(info: dict, episodes: list[dict], path: Path, n_traces: int) -> None:
    from matplotlib.patches import Patch

    plt = _plt()
    fps = float(info.get("fps") or schema.FPS)
    contact = ((info.get("vt") or {}).get("labels") or {}).get("contact") or {}
    on, off = contact.get("on_force"), contact.get("off_force")
    chosen = _pick_trace_episodes(episodes, max(1, n_traces))
    fig, axes = plt.subplots(len(chosen), 1, figsize=(11, 2.6 * len(chosen) + 0.6), squeeze=False)
    for ax, e in zip(axes[:, 0], chosen):
        ft = e["ft"]
        n, samples = ft.shape[0], ft.shape[1]
        mag = np.linalg.norm(ft[..., :3].astype(np.float64), axis=-1)  # (n, samples)
        # Sample k of the window observed at frame t was read (samples - 1 - k) ms before t / fps.
        times = np.arange(n)[:, None] / fps - (samples - 1 - np.arange(samples))[None, :] / 1000.0
        xs = np.concatenate([np.append(times[t], np.nan) for t in range(n)])
        ys = np.concatenate([np.append(mag[t], np.nan) for t in range(n)])
        peak = float(np.nanmax(mag)) if mag.size else 0.0
        top = max(peak * 1.35, (on or 1.0) * 1.6)  # headroom for the label band at the top
        for t in np.flatnonzero(e["truth"]):
            ax.axvspan(t / fps, (t + 1) / fps, color="tab:orange", alpha=0.25, lw=0)
        for t in np.flatnonzero(e["label"]):
            ax.axvspan(t / fps, (t + 1) / fps, ymin=0.9, ymax=1.0, color="tab:blue", alpha=0.7, lw=0)
        ax.plot(xs, ys, color="black", lw=0.8)
        left, right = -samples / 1000.0, n / fps
        if on is not None:
            ax.axhline(on, color="tab:red", ls="--", lw=0.8)
            ax.text(right, on, f" on {on:g} N", color="tab:red", fontsize=7, va="center", ha="left")
        if off is not None:
            ax.axhline(off, color="tab:purple", ls=":", lw=0.8)
            ax.text(right, off, f" off {off:g} N", color="tab:purple", fontsize=7, va="center", ha="left")
        ax.set_ylim(0, top)
        if on is not None and peak > 20 * on:
            # Contact forces dwarf the thresholds: linear up to 2 x on_force, logarithmic above.
            ax.set_yscale("symlog", linthresh=2 * on, linscale=1.0)
            ax.set_ylim(0, peak * 4)
        if not (e["truth"].any() or e["label"].any()):
            ax.text(0.5, 0.8, "no contact in this episode (truth and label)", transform=ax.transAxes,
                    ha="center", fontsize=9, color="0.35")
        ax.set_xlim(left, right)
        ax.set_ylabel("|F| (N)" + (f"\nlog scale above {2 * on:g} N" if ax.get_yscale() == "symlog" else ""))
        agree = float(np.mean(e["label"] == e["truth"])) if n else float("nan")
        ax.set_title(f"episode {e['episode']} ({e['peg']}, {e['policy']}, outcome {e['outcome']}): contact frames "
                     f"truth {int(e['truth'].sum())}, label {int(e['label'].sum())}; label = truth on {agree:.0%} "
                     f"of {n} frames", fontsize=9)
    axes[-1, 0].set_xlabel("time (s); each segment is one 32 ms F/T window at 1 kHz, one per 50 ms frame")
    handles = [plt.Line2D([], [], color="black", lw=0.8, label="|F| per sample"),
               Patch(color="tab:orange", alpha=0.25, label="truth: contact during t -> t+1"),
               Patch(color="tab:blue", alpha=0.7, label="label.contact_next (heuristic)")]
    fig.legend(handles=handles, loc="upper right", fontsize=8, ncol=3, frameon=False)
    fig.suptitle("F/T force magnitude and contact", fontsize=11, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --- outcomes.png ------------------------------------------------------------------------------
def _plot_outcomes(n: dict, path: Path) -> None:
    plt = _plt()
    policies = sorted(n["outcomes_by_policy"], key=lambda p: schema.POLICY_IDS.get(p, 99))
    fig, ax = plt.subplots(figsize=(7, 4))
    x = np.arange(len(OUTCOME_LABELS))
    width = 0.8 / max(len(policies), 1)
    colours = {"random": "tab:gray", "heuristic": "tab:green"}
    for i, p in enumerate(policies):
        counts = [n["outcomes_by_policy"][p].get(o, 0) for o in OUTCOME_LABELS]
        total = sum(counts)
        bars = ax.bar(x - 0.4 + width * (i + 0.5), counts, width, color=colours.get(p),
                      label=f"{p} ({total} episode{'s' if total != 1 else ''})")
        ax.bar_label(bars, fontsize=8)
    ax.set_xticks(x, OUTCOME_LABELS)
    ax.set_xlabel("outcome at the end of the episode (truth.outcome)")
    ax.set_ylabel("episodes")
    top = max([1] + [c for d in n["outcomes_by_policy"].values() for c in d.values()])
    ax.set_ylim(0, top * 1.2 + 0.5)
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.legend(title="policy", fontsize=8)
    ax.set_title(f"Episode outcomes by policy ({n['episodes']} episodes)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
