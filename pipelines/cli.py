"""`vt`: one command line for every stage. Each subcommand is a thin shell over a library function.

Every subcommand takes --json: the human-readable output stays, and the last
line printed is one JSON object with the results (or {"error": ...}).
Exit status: 0 on success, 2 on bad input, 74 when the environment fails a write
(a full disk, a read-only or unwritable target: one line, what was written before
is kept), 75 when another live vt process writes the same output, 130 when
interrupted, 1 on any other failure.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from typing import Any, Callable

import vtdata  # noqa: F401  (sets MUJOCO_GL before mujoco loads, registers the env)
from vtdata.cell.shapes import PEG_SHAPES
from vtdata.policies import POLICY_NAMES

from vtdata.files import EXIT_BUSY, EXIT_IO, OutputBusyError, io_problem, json_default

from pipelines.argtypes import non_negative_float, non_negative_int, positive_float, positive_int

class UsageError(Exception):
    """Bad input from the user: the message names the value and what is allowed."""


# --- argument types -------------------------------------------------------------
def peg_list(text: str) -> list[str]:
    """'all', one shape, or a comma-separated list of shapes."""
    if text == "all":
        return list(PEG_SHAPES)
    pegs = [p.strip() for p in text.split(",") if p.strip()]
    bad = [p for p in pegs if p not in PEG_SHAPES]
    if bad or not pegs:
        raise argparse.ArgumentTypeError(
            f"unknown peg {', '.join(map(repr, bad)) or repr(text)}; choose from: all, {', '.join(PEG_SHAPES)} "
            f"(or a comma-separated list)")
    return pegs


def single_peg(text: str) -> str:
    if text not in PEG_SHAPES:
        raise argparse.ArgumentTypeError(f"unknown peg {text!r}; choose from: {', '.join(PEG_SHAPES)}")
    return text



def step_window(text: str) -> tuple[int, int]:
    """START:END, in policy steps, END exclusive."""
    try:
        start, end = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START:END in steps (e.g. 100:150), got {text!r}") from None
    if not 0 <= start < end:
        raise argparse.ArgumentTypeError(f"expected 0 <= START < END, got {text!r}")
    return start, end


def push_spec(text: str) -> tuple[int, float]:
    """STEP:FORCE_N, a horizontal push along +y of FORCE_N newtons starting at STEP."""
    try:
        step, force = text.split(":")
        step, force = int(step), float(force)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected STEP:FORCE_N (e.g. 80:30), got {text!r}") from None
    if step < 0 or not (0 < abs(force) <= 500):
        raise argparse.ArgumentTypeError(f"expected STEP >= 0 and 0 < |FORCE_N| <= 500, got {text!r}")
    return step, force


# --- output -----------------------------------------------------------------------
def _emit(args, result: dict[str, Any]) -> None:
    if getattr(args, "json", False):
        print(json.dumps(result, default=json_default))




def _progress(total: int, desc: str, enabled: bool = True):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", file=sys.stderr, disable=not enabled, dynamic_ncols=True)


# --- vt eval ----------------------------------------------------------------------
def make_cell(peg: str, **options):
    """A cell for one peg (module-level, so that worker processes can build it)."""
    from vtdata.cell.env import PegInsertionEnv

    return PegInsertionEnv(peg=peg, **options)


def make_scripted(name: str, env):
    from vtdata.policies import make_policy

    return make_policy(name, env.config.max_displacement)


def policy_spec(text: str) -> str:
    """A scripted policy name or a policy directory written by `vt train-policy`."""
    if text in POLICY_NAMES:
        return text
    from pathlib import Path

    if Path(text).expanduser().is_dir():
        return str(Path(text).expanduser())
    raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(map(repr, POLICY_NAMES))}, "
                                     f"or a policy directory written by `vt train-policy`)")


def cmd_eval(args) -> dict:
    from vtdata.cell.env import CellConfig
    from vtrl.evaluation import results_table, rollouts, run_episode, summarize, write_video

    trained = None
    if args.policy not in POLICY_NAMES:
        from vtrl.policy import PolicyMismatchError, load_policy

        try:
            trained = load_policy(args.policy)
        except PolicyMismatchError as exc:
            raise UsageError(str(exc)) from None
    if args.record is not None and not str(args.record).lower().endswith(".mp4"):
        raise UsageError(f"--record must name an .mp4 file, got {args.record!r}")
    pegs = args.peg or ([trained.config.peg] if trained is not None else ["square"])
    options: dict[str, Any] = {"clearance_mm": args.clearance_mm}
    if trained is not None:  # the cell the policy was trained in, unless asked otherwise
        options["image_size"] = trained.config.image_size if args.image_size is None else args.image_size
        options["max_steps"] = trained.config.max_steps
        options.update(trained.config.sensor_options())
        options.update(trained.config.placement_options())
        if trained.features.kind == "privileged" and args.record is None:
            options["camera"] = False  # the privileged state uses no image
    elif args.image_size is not None:
        options["image_size"] = args.image_size
    if args.max_steps is not None:
        options["max_steps"] = args.max_steps
    if args.box_range_mm is not None:
        from vtrl.policy import PolicyConfig

        try:
            options.update(PolicyConfig(box_range_mm=args.box_range_mm).placement_options())
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.occlude is not None:
        options["occlude"] = args.occlude
    if args.push is not None:
        options["push_step"], force = args.push
        options["push_force"] = (0.0, force, 0.0)
    for peg in pegs:  # validate every option before any work starts
        try:
            cell = CellConfig(peg=peg, **options)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        if trained is not None:
            try:
                trained.check_cell(cell, cross_peg=args.cross_peg)
            except ValueError as exc:
                raise UsageError(str(exc)) from None
    if trained is not None:  # the encoder's modalities and image size against the cell's observation
        probe = make_cell(pegs[0], **options)
        try:
            trained.features.check(probe.observation_space, "the cell")
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        finally:
            probe.close()
        from vtrl.policy import make_policy_runner

        make_policy = functools.partial(make_policy_runner, str(trained.directory), cross_peg=args.cross_peg,
                                        deterministic=not args.stochastic)
    else:
        if args.stochastic:
            raise UsageError("--stochastic samples a trained policy's actions: give --policy a policy directory "
                             "(vt train-policy --out)")
        make_policy = functools.partial(make_scripted, args.policy)
    label = args.policy if trained is None else f"{trained.directory} (trained on {trained.config.peg})"

    counts = {"completed": 0, "inserted": 0, "touched": 0, "failed": 0}
    bar = _progress(len(pegs) * args.episodes, f"eval {args.policy if trained is None else 'policy'}", not args.quiet)
    started = time.perf_counter()

    def tick(result):
        counts[result.outcome] += 1
        bar.set_postfix(counts, refresh=False)
        bar.update()

    results = rollouts(functools.partial(make_cell, **options), make_policy, pegs, args.episodes, args.seed,
                       workers=args.workers, progress=tick)
    bar.close()
    elapsed = time.perf_counter() - started
    by_peg = {peg: summarize(r for r in results if r.peg == peg) for peg in pegs}
    overall = summarize(results)
    if sum(overall[k] for k in counts) != overall["episodes"] or overall["episodes"] != len(pegs) * args.episodes:
        raise RuntimeError(f"outcome counts {[overall[k] for k in counts]} do not add up to {overall['episodes']}")
    print(f"policy {label}, {args.episodes} episodes per peg, seed {args.seed}, "
          f"clearance {args.clearance_mm:g} mm")
    print(results_table(by_peg))
    print(f"{len(results)} episodes, {sum(r.steps for r in results)} steps in {elapsed:.1f} s")
    result = {
        "command": "eval",
        "policy": args.policy,
        "seed": args.seed,
        "episodes_per_peg": args.episodes,
        "clearance_mm": args.clearance_mm,
        "options": options,
        "pegs": by_peg,
        "overall": overall,
        "seconds": round(elapsed, 2),
    }
    if args.stochastic:
        result["stochastic"] = True
    if trained is not None:
        result["trained"] = {"peg": trained.config.peg, "image_size": trained.config.image_size,
                             "encoder": trained.meta["encoder"].get("source_path") or "privileged state",
                             "encoder_weights_sha256": trained.meta["encoder"].get("weights_sha256"),
                             "updates": trained.meta["progress"]["updates"],
                             "episodes": trained.meta["progress"]["episodes"]}
    if args.record is not None:  # episode 0 of the first peg again (same seed: the same episode), filmed
        env = make_cell(pegs[0], **options)
        try:
            frames: list = []
            episode = run_episode(env, make_policy(env), args.seed, 0, on_observation=lambda o: frames.append(o["rgb"]))
        finally:
            env.close()
        video = write_video(args.record, frames)
        video.update(peg=pegs[0], episode=0, outcome=episode.outcome, steps=episode.steps)
        print(f"recorded episode 0 ({pegs[0]}, {episode.outcome}, {episode.steps} steps) to {args.record}: "
              f"{video['frames']} frames {video['width']}x{video['height']} at {video['fps']} fps")
        result["record"] = video
    return result


# --- vt collect / label / merge -----------------------------------------------------
def _taxels(text: str) -> tuple[int, int]:
    import argparse

    try:
        rows, cols = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ROWS,COLUMNS (two whole numbers, e.g. 16,16), got {text!r}")
    return rows, cols


def cmd_collect(args) -> dict:
    from pathlib import Path

    from vtdata.collect import CollectConfig, collect
    from vtdata.labels import AlignmentParams, ContactParams

    try:
        config = CollectConfig(
            policy=args.policy, pegs=tuple(args.peg), episodes=args.episodes, seed=args.seed,
            first_episode=args.first_episode, heuristic_share=args.heuristic_share, max_steps=args.max_steps,
            settle_steps=args.settle_steps, explore_with=args.explore_with, explore_steps=args.explore_steps,
            clearance_mm=args.clearance_mm, image_size=args.image_size,
            tactile=args.tactile, tactile_size=args.tactile_size, tactile_noise=args.tactile_noise,
            contact=ContactParams(on_force=args.contact_on_n, off_force=args.contact_off_n),
            alignment=AlignmentParams(min_shift=args.shift_min, max_shift=args.shift_max, seed=args.seed,
                                      min_distance_mm=args.min_distance_mm),
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    from tqdm import tqdm

    bar = tqdm(total=args.episodes, desc="collect", unit="ep", file=sys.stderr, disable=args.quiet,
               dynamic_ncols=True)
    counts = {"completed": 0, "inserted": 0, "touched": 0, "failed": 0}
    frames = [0]
    started = time.perf_counter()

    def tick(summary):
        counts[summary["outcome"]] += 1
        frames[0] += summary["frames"]
        rate = frames[0] / max(time.perf_counter() - started, 1e-9)
        bar.set_postfix({"frames/s": f"{rate:.0f}", **counts}, refresh=False)
        bar.update()

    result = collect(config, Path(args.out), workers=args.workers, resume=args.resume, progress=tick,
                     publish_every=args.publish_every)
    bar.close()
    print(f"wrote {args.out}: {result['episodes']} episodes, {result['frames']} frames"
          + (f" in {result['seconds']:.1f} s ({result['frames_per_s']:.0f} frames/s, {args.workers} workers)"
             if "seconds" in result else ""))
    if "outcomes" in result:
        print("outcomes: " + ", ".join(f"{k} {v}" for k, v in result["outcomes"].items())
              + "; policies: " + ", ".join(f"{k} {v}" for k, v in result["policies"].items()))
    return {"command": "collect", "out": args.out, **result}


def cmd_label(args) -> dict:
    from pathlib import Path

    from vtdata.labels import AlignmentParams, ContactParams
    from vtdata.merge import merge_datasets, read_info

    try:
        contact = ContactParams(on_force=args.contact_on_n, off_force=args.contact_off_n,
                                filter_samples=args.contact_filter)
        alignment = AlignmentParams(min_shift=args.shift_min, max_shift=args.shift_max, seed=args.shift_seed,
                                    min_distance_mm=args.min_distance_mm)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    source = Path(args.dataset)
    read_info(source)
    result = merge_datasets([source], Path(args.out), contact=contact, alignment=alignment,
                            vt_meta={"relabeled_from": str(source.resolve())})
    print(f"wrote {args.out}: {result['episodes']} episodes, {result['frames']} frames, labels recomputed "
          f"(contact on {contact.on_force:g} N / off {contact.off_force:g} N, shifts "
          f"{alignment.min_shift}..{alignment.max_shift} steps)")
    return {"command": "label", "out": args.out, **result}


def cmd_merge(args) -> dict:
    from pathlib import Path

    from vtdata.labels import AlignmentParams, ContactParams
    from vtdata.merge import merge_datasets, read_info

    sources = [Path(p) for p in args.datasets]
    vt = (read_info(sources[0]).get("vt") or {}).get("labels") or {}
    contact = ContactParams(**vt["contact"]) if "contact" in vt else ContactParams()
    alignment = AlignmentParams(**vt["alignment"]) if "alignment" in vt else AlignmentParams()
    result = merge_datasets(sources, Path(args.out), contact=contact, alignment=alignment,
                            vt_meta={"merged_from": [str(p.resolve()) for p in sources]})
    print(f"wrote {args.out}: {result['episodes']} episodes, {result['frames']} frames from {len(sources)} datasets")
    return {"command": "merge", "out": args.out, **result}


def _step_range(text: str) -> tuple[int, int]:
    try:
        lo, hi = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not LO:HI (two whole numbers, e.g. 0:80)") from None
    if not 0 <= lo <= hi:
        raise argparse.ArgumentTypeError(f"{text!r}: need 0 <= LO <= HI")
    return lo, hi


# --- vt bench ---------------------------------------------------------------------
def cmd_bench_env(args) -> dict:
    from vtdata.cell.bench import bench_env, pin_to_one_core

    core = pin_to_one_core()
    result = bench_env(peg=args.peg, steps=args.steps, seed=args.seed, image_size=args.image_size,
                       repeats=args.repeats)
    result.update(command="bench env", core=core)
    print(f"env   {result['env_steps_per_s']:8.1f} steps/s  (RGB-D {args.image_size} px + 32x6 F/T, "
          f"one core{'' if core is None else f' #{core}'})")
    print(f"floor {result['floor_steps_per_s']:8.1f} steps/s  (same physics steps and renders, no Python around)")
    print(f"env / floor time ratio: {result['env_over_floor']:.3f}")
    return result


def cmd_bench_collect(args) -> dict:
    from vtdata.bench_collect import bench_collect

    result = bench_collect(episodes=args.episodes, max_steps=args.max_steps, image_size=args.image_size,
                           workers=args.workers)
    names = {"lerobot": "lerobot's recording API (the reference)", "direct": "vt's episode writer"}
    for run in result["runs"]:
        print(f"{names[run['writer']]:<41} {run['workers']} worker{'s' if run['workers'] > 1 else ' '}: "
              f"{run['frames_per_s']:7.1f} labelled frames/s end to end ({run['frames']} frames in "
              f"{run['seconds']:.1f} s, finalized dataset; per frame in a worker: simulate "
              f"{run['simulate_ms_per_frame']:.1f} ms, write {run['write_ms_per_frame']:.1f} ms)")
    k = result["target_workers"]
    if "direct_over_lerobot" in result:
        print(f"vt's writer / lerobot's, {k} workers, same run: {result['direct_over_lerobot']:.2f}x")
    if "speedup" in result:
        print(f"vt's writer, {k} workers / 1: {result['speedup']:.2f}x")
    if "target_met" in result:
        print(f"target {result['target_frames_per_s']:.0f} labelled frames/s with {k} workers: "
              f"{'met' if result['target_met'] else 'not met'}")
    result["command"] = "bench collect"
    return result


# --- vt render --------------------------------------------------------------------
def cmd_render(args) -> dict:
    import cv2
    import numpy as np

    from vtdata.cell.env import PegInsertionEnv
    from vtdata.policies import make_policy

    if not args.out.lower().endswith(".png"):
        raise UsageError(f"--out must name a .png file, got {args.out!r}")
    tiles = []
    for peg in args.peg:
        env = PegInsertionEnv(peg=peg, image_size=args.image_size)
        obs, info = env.reset(seed=args.seed)
        policy = make_policy("heuristic", env.config.max_displacement)
        policy.reset(np.random.default_rng(args.seed), info)
        for _ in range(args.steps):
            obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
            if terminated or truncated:
                break
        env.close()
        rgb = obs["rgb"]
        depth = obs["depth"][..., 0]
        near, far = float(depth.min()), float(depth.max())
        scaled = np.clip((depth - near) / max(far - near, 1e-6), 0, 1)
        depth_img = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
        tiles.append(np.concatenate([cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), depth_img], axis=0))
    image = np.concatenate(tiles, axis=1)
    if not cv2.imwrite(args.out, image):
        raise UsageError(f"could not write {args.out!r}: does its folder exist?")
    print(f"wrote {args.out}: {image.shape[1]}x{image.shape[0]} px, camera 'front' RGB (top) and depth "
          f"(bottom, near = bright) for {', '.join(args.peg)}")
    return {"command": "render", "out": args.out, "pegs": args.peg, "width": image.shape[1],
            "height": image.shape[0]}


# --- parser -----------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse, plus the --json contract for usage errors: the last line is {"error": ...}."""

    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        if "--json" in sys.argv[1:]:
            print(json.dumps({"command": self.prog.removeprefix("vt ").strip(), "error": message}))
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    common = _Parser(add_help=False)
    common.add_argument("--json", action="store_true",
                        help="print one JSON object with the results as the last line of output")
    common.add_argument("--quiet", action="store_true", help="no progress bars")

    parser = _Parser(
        prog="vt",
        description="Vision-and-touch representations for contact-rich manipulation: a MuJoCo iiwa "
                    "peg-insertion cell, LeRobot datasets, self-supervised models and TRPO policies.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=_Parser)

    ev = sub.add_parser("eval", parents=[common], help="run a policy in the cell and count outcomes",
                        description="Run episodes of a policy and report, per peg, the paper's outcome counts "
                                    "(completed / inserted / touched / failed), the completion rate and the "
                                    "mean reward as %% of the maximum.")
    ev.add_argument("--policy", type=policy_spec, default="heuristic", metavar="heuristic|random|DIR",
                    help="scripted policy, or a policy directory from `vt train-policy` (deterministic actions; "
                         "default: heuristic)")
    ev.add_argument("--stochastic", action="store_true",
                    help="a trained policy's actions drawn from its Gaussian (each episode's own generator, so a seed "
                         "gives the same episodes) instead of its mean: how much its exploration noise completes")
    ev.add_argument("--peg", type=peg_list, default=None, help="peg shape, 'all', or a comma-separated list "
                    f"of: {', '.join(PEG_SHAPES)} (default: square; a trained policy: its own peg)")
    ev.add_argument("--episodes", type=positive_int, default=20, help="episodes per peg (default: 20)")
    ev.add_argument("--seed", type=non_negative_int, default=0, help="evaluation seed (default: 0)")
    ev.add_argument("--clearance-mm", type=positive_float, default=2.0,
                    help="diametral hole clearance in mm (default: 2.0, as in the paper)")
    ev.add_argument("--max-steps", type=positive_int, default=None, help="time limit in 20 Hz steps (default: 500)")
    ev.add_argument("--box-range-mm", type=non_negative_float, default=None, metavar="MM",
                    help="box placements within +-MM of the centre of the cell's range (0: fixed; default: a trained "
                         "policy's own, else the cell's 120 x 240 mm)")
    ev.add_argument("--occlude", type=step_window, default=None, metavar="START:END",
                    help="black out the camera for steps START..END-1")
    ev.add_argument("--push", type=push_spec, default=None, metavar="STEP:FORCE_N",
                    help="push the arm sideways (+y, world) with FORCE_N newtons for 0.2 s from STEP")
    ev.add_argument("--workers", type=positive_int, default=1, help="worker processes (default: 1)")
    ev.add_argument("--image-size", type=positive_int, default=None,
                    help="camera pixels (default: a trained policy's, else 128); a trained policy needs its own")
    ev.add_argument("--record", default=None, metavar="FILE.mp4",
                    help="also save episode 0 of the first peg as a video of the camera's RGB frames")
    ev.add_argument("--cross-peg", action="store_true",
                    help="allow a trained policy on pegs other than the one it was trained on (transfer tests)")
    ev.set_defaults(func=cmd_eval)

    from vtdata.policies import COLLECT_POLICIES

    co = sub.add_parser("collect", parents=[common], help="roll out policies and write a labelled LeRobot dataset",
                        description="Roll out scripted policies in the cell and write a finalized LeRobot v3.0 "
                                    "dataset (20 fps) with automatic labels: optical flow from kinematics, "
                                    "contact in the next control cycle from the F/T stream, time-misaligned "
                                    "partners. Same seed and config give the same dataset whatever --workers. "
                                    "Interrupted? Rerun with --resume.")
    co.add_argument("--policy", choices=COLLECT_POLICIES, default="mixed",
                    help="scripted policy; mixed draws one per episode (default: mixed)")
    co.add_argument("--peg", type=peg_list, default=["square"], help="peg shape(s): all, one, or a comma list; "
                    "episode i uses the (i mod n)-th (default: square)")
    co.add_argument("--episodes", type=positive_int, required=True, help="number of episodes")
    co.add_argument("--seed", type=non_negative_int, default=0, help="collection seed (default: 0)")
    co.add_argument("--out", required=True, help="output dataset directory (must not exist, unless --resume)")
    co.add_argument("--workers", type=positive_int, default=1, help="simulation processes (default: 1)")
    co.add_argument("--resume", action="store_true", help="continue an interrupted collection into --out")
    co.add_argument("--first-episode", type=non_negative_int, default=0,
                    help="global index of the first episode, for shards collected on several machines "
                         "(shard k of m episodes: --first-episode k*m); merge them with `vt merge`")
    co.add_argument("--publish-every", type=float, default=10.0, metavar="SECONDS",
                    help="while collecting, update --out with the finished episodes at most this often "
                         "(default: 10; 0: after every episode)")
    co.add_argument("--heuristic-share", type=float, default=0.5,
                    help="mixed: share of episodes driven by the heuristic (default: 0.5)")
    co.add_argument("--max-steps", type=positive_int, default=250, help="steps per episode at most (default: 250)")
    co.add_argument("--settle-steps", type=non_negative_int, default=0, metavar="N",
                    help="a completed episode goes on N more steps, the peg pressed on the hole's floor, so that the "
                         "robot's own F/T contact at the floor's height marks the completion (the hindsight hole "
                         "target needs it; default: 0, stop at completion)")
    co.add_argument("--explore-with", default=None, metavar="POLICY_DIR",
                    help="--policy explore: a trained policy (vt train-policy --out, deterministic) drives the first "
                         "phase instead of random motion, then the heuristic inserts: the data holds the states that "
                         "policy visits, each labelled by the insertion that follows")
    co.add_argument("--explore-steps", type=_step_range, default=(0, 80), metavar="LO:HI",
                    help="--policy explore: steps of the first phase, drawn per episode in [LO, HI] (default: 0:80)")
    co.add_argument("--clearance-mm", type=positive_float, default=2.0)
    co.add_argument("--image-size", type=positive_int, default=128)
    co.add_argument("--tactile", action="store_true",
                    help="tactile pads at the grasp: record observation.tactile (two taxel images per frame)")
    co.add_argument("--tactile-size", type=_taxels, default=(16, 16), metavar="ROWS,COLUMNS",
                    help="taxels per pad with --tactile (default: 16,16)")
    co.add_argument("--tactile-noise", type=float, default=0.02, metavar="N",
                    help="tactile noise, standard deviation per taxel in N (default: 0.02)")
    _label_args(co)
    co.set_defaults(func=cmd_collect)

    lb = sub.add_parser("label", parents=[common], help="recompute the labels that need no simulation",
                        description="Write a copy of DATASET with the contact and misalignment labels "
                                    "recomputed from new parameters (the flow needs the simulator and is kept).")
    lb.add_argument("dataset", help="a vt dataset directory")
    lb.add_argument("--out", required=True, help="output directory (must not exist)")
    _label_args(lb)
    lb.add_argument("--contact-filter", type=positive_int, default=4, help="moving-average samples (default: 4)")
    lb.add_argument("--shift-seed", type=non_negative_int, default=0, help="seed of the partner draws (default: 0)")
    lb.set_defaults(func=cmd_label)

    mg = sub.add_parser("merge", parents=[common], help="merge vt datasets (e.g. shards from several machines)",
                        description="Merge vt datasets in the order given into one. Episodes keep their data; "
                                    "indices, tasks, misaligned partners and stats are recomputed.")
    mg.add_argument("datasets", nargs="+", help="dataset directories, in order")
    mg.add_argument("--out", required=True, help="output directory (must not exist)")
    mg.set_defaults(func=cmd_merge)

    from pipelines import datasets_cli, inspect_cli, repr_cli

    datasets_cli.register(sub, common)
    inspect_cli.register(sub, common)
    repr_cli.register(sub, common)
    from pipelines import run_cli

    run_cli.register(sub, common)

    bench = sub.add_parser("bench", help="benchmarks that print figures measured side by side")
    bench_sub = bench.add_subparsers(dest="target", metavar="TARGET", required=True, parser_class=_Parser)
    be = bench_sub.add_parser("env", parents=[common], help="env steps/s against its own floor, on one core",
                              description="Env steps/s with the full observation (RGB-D and the F/T window), "
                                          "next to the floor measured in the same run: the same physics steps "
                                          "and renders with no Python around them. Pinned to one core.")
    be.add_argument("--peg", type=single_peg, default="square")
    be.add_argument("--steps", type=positive_int, default=300, help="env steps per run (default: 300)")
    be.add_argument("--repeats", type=positive_int, default=5,
                    help="paired runs of env and floor; medians are reported (default: 5)")
    be.add_argument("--image-size", type=positive_int, default=128)
    be.add_argument("--seed", type=non_negative_int, default=0)
    be.set_defaults(func=cmd_bench_env)
    bc = bench_sub.add_parser("collect", parents=[common], help="labelled frames/s into a finalized dataset",
                              description="Collect the same dataset three times in one run - with lerobot's "
                                          "frame-by-frame recording API as the shard writer (the reference) and "
                                          "with vt's episode writer on --workers workers, and with vt's on 1 - and "
                                          "report labelled frames/s end to end (start-up, simulation, labels, "
                                          "encoding, merge) for each, vt's over lerobot's and the speed-up.")
    bc.add_argument("--workers", type=positive_int, default=2, help="worker count of the comparison (default: 2)")
    bc.add_argument("--episodes", type=positive_int, default=20, help="episodes per run (default: 20)")
    bc.add_argument("--max-steps", type=positive_int, default=250, help="frames per episode (default: 250)")
    bc.add_argument("--image-size", type=positive_int, default=128)
    bc.set_defaults(func=cmd_bench_collect)
    from pipelines import load_cli

    load_cli.add_bench_load(bench_sub, common)
    repr_cli.add_bench_train(bench_sub, common)
    from pipelines import policy_cli

    policy_cli.register(sub, common, bench_sub)

    rd = sub.add_parser("render", parents=[common], help="save what the camera sees as a PNG",
                        description="Reset the cell, optionally run the heuristic for a few steps, and save "
                                    "the camera's RGB and depth images side by side.")
    rd.add_argument("--peg", type=peg_list, default=["square"], help="peg shape, 'all', or a comma-separated list")
    rd.add_argument("--out", required=True, help="output .png file")
    rd.add_argument("--image-size", type=positive_int, default=256, help="pixels (default: 256)")
    rd.add_argument("--seed", type=non_negative_int, default=0)
    rd.add_argument("--steps", type=non_negative_int, default=0,
                    help="heuristic steps to run before the picture (default: 0, the start pose)")
    rd.set_defaults(func=cmd_render)
    return parser


def _label_args(parser) -> None:
    parser.add_argument("--contact-on-n", type=positive_float, default=2.0,
                        help="contact heuristic: smoothed |F| above this turns contact on (N, default: 2)")
    parser.add_argument("--contact-off-n", type=positive_float, default=1.0,
                        help="contact heuristic: below this turns it off (N, default: 1)")
    parser.add_argument("--shift-min", type=positive_int, default=2,
                        help="misaligned partners: smallest time shift in steps (default: 2)")
    parser.add_argument("--shift-max", type=positive_int, default=10,
                        help="misaligned partners: largest time shift in steps (default: 10)")
    parser.add_argument("--min-distance-mm", type=float, default=0.0,
                        help="misaligned partners: the partner's end effector at least this far away, redrawn "
                             "otherwise (default: 0 = off; the released code used 60)")


RESUMABLE_COMMANDS = ("collect", "train-repr", "train-policy")


def _io_hint(args, problem: str) -> str:
    """What to do after a failed write: make room or choose a writable place, then rerun."""
    fix = "free some space" if "space" in problem or "quota" in problem or "too large" in problem else \
        "choose a folder you can write to"
    if args.command in RESUMABLE_COMMANDS:
        return f"what was finished before is kept: {fix} and rerun with --resume"
    if args.command == "run":
        return f"finished stages are kept: {fix} and rerun `vt run` to continue"
    return f"nothing was published: {fix} and rerun"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable = args.func
    from vtdata.store import StoreError

    def fail(message: str, status: int) -> int:
        print(f"vt {args.command}: error: {message}", file=sys.stderr)
        _emit(args, {"command": args.command, "error": message, "exit_code": status})
        return status

    try:
        result = func(args)
    except (UsageError, ValueError, FileExistsError, FileNotFoundError, NotADirectoryError,
            IsADirectoryError) as exc:
        return fail(str(exc), 2)
    except KeyboardInterrupt:
        hint = " (finished episodes are kept; rerun with --resume)" if args.command == "collect" else ""
        print(f"vt {args.command}: interrupted{hint}", file=sys.stderr)
        return 130
    except OutputBusyError as exc:
        return fail(str(exc), EXIT_BUSY)
    except Exception as exc:  # noqa: BLE001
        problem = io_problem(exc)
        if problem is not None:  # the environment, not the input: one line, nothing written before is lost
            return fail(f"{problem}; {_io_hint(args, problem)}", EXIT_IO)
        if isinstance(exc, (RuntimeError, StoreError)):  # a failure that is not the user's input
            return fail(str(exc), 1)
        raise
    _emit(args, result)
    return int(result.get("exit_code", 0)) if isinstance(result, dict) else 0


if __name__ == "__main__":
    sys.exit(main())
