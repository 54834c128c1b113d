"""`vt train-policy` and `vt bench policy`: TRPO policies on a frozen representation.

Wired into pipelines/cli.py with ``register(subparsers, common, bench_subparsers)``. `vt eval --policy DIR`
(pipelines/cli.py) evaluates what train-policy writes. Bad input (an unknown peg, a non-positive number, an
image size other than the encoder's, an encoder whose modalities the cell lacks, an output folder that
holds a policy already, a resume with other settings) raises ValueError before any training starts.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pipelines.argtypes import non_negative_int, number, positive_int
from typing import Any

CONTACT_FORMS = ("seconds", "bounded")  # vtrl.encoded_env.CONTACT_FORMS, named here so that --help stays light

TRAIN_DESCRIPTION = """\
Train a TRPO policy (sb3-contrib, MLP 128-128) for peg insertion on top of a frozen representation: each
observation (RGB-D, F/T, proprioception) is encoded by the encoder into z once per step, and the policy
maps z to a tip displacement. --encoder none trains on the privileged low-dimensional state instead (the
peg tip in the hole frame and other simulator ground truth: the upper-bound baseline).

Training runs whole TRPO updates (--steps-per-update env steps each) until --episodes episodes have
finished. DIR gets, after every update: model.safetensors (policy network), trpo.zip (to resume),
train_state.pt, encoder/ (a copy of the encoder), episodes.jsonl, eval.jsonl (periodic deterministic and
stochastic evaluation), training_curve.png, checkpoint.json (config, the encoder's identity: path, sha256
of its weights, its dataset's immutable id; peg, image size, seed, code version; sha256 of the files) and
README.md (the model card). `vt push DIR NAME@VERSION` publishes it; `vt eval --policy DIR` evaluates it.
--resume continues DIR from its last update (the episodes running at the stop are restarted).

examples:
  vt train-policy --encoder runs/repr-v2 --peg square --episodes 400 --out runs/policy-square
  vt train-policy --encoder none --peg square --episodes 400 --out runs/policy-privileged --image-size 32"""

BENCH_DESCRIPTION = """\
Steps/s of the whole TRPO loop (rollout with the frozen encoder and the policy, plus the update) next to
the bare env's steps/s (same cell and image size, random actions, same VecEnv kind and --envs), measured
alternately in one run after a warm-up; medians of --repeats runs and their ratio (target >= 0.75). Then
the bare env in the other layouts this machine runs it in (one env in this process, one subprocess env per
core, two envs per core grouped in a process per core), each timed in the same run, and the TRPO loop
against the fastest of them (target >= 0.7); with an encoder, its FLOPs per observation and the time they
take at this core's dense matmul rate, beside the measured ms per observation. --device cuda runs the
policy, its update and the in-process encoder (one env, or --vec-env dummy) on the GPU; subprocess
workers encode on their CPU cores."""

BENCH_GPU_DESCRIPTION = """The GPU script: on a machine with CUDA, representation-training samples/s (the reference model and vt's,
the same batch, resolution and losses) and TRPO-loop steps/s (--envs envs in one process, the encoder, the
policy and its update on the device), each timed on the CPU and on the GPU in the same run, beside the
CPU's fastest layout for the loop (two envs per core, grouped); ratios to the CPU. Without --encoder the
loop runs on an encoder trained here for one epoch on a small dataset collected here (its weights do not
change its cost). About 3-5 minutes on a 16-core GPU machine. On a machine without CUDA it stops at once
and says so: no GPU figure is measured there."""








def _image_size(encoder, given: int | None) -> int:
    from vtrl.policy import resolve_encoder

    enc_dir, _ = resolve_encoder(encoder)
    if enc_dir is None:  # the privileged state ignores the images; the end-to-end encoder sees them
        return given or (64 if str(encoder).strip().lower() == "end-to-end" else 32)
    from vtdata.model_store import read_checkpoint

    size = int((read_checkpoint(enc_dir).get("model_config") or {}).get("image_size") or 0)
    if given is not None and given != size:
        raise ValueError(f"--image-size {given} differs from the encoder's {size} px (the encoder would see images "
                         f"it was not trained on): use --image-size {size} or leave it out")
    return size


def cmd_train_policy(args) -> dict[str, Any]:
    from vtrl.policy import PolicyConfig, train_policy

    image_size = _image_size(args.encoder, args.image_size)
    config = PolicyConfig(
        peg=args.peg, episodes=args.episodes, seed=args.seed, envs=args.envs, max_steps=args.max_steps,
        image_size=image_size, clearance_mm=args.clearance_mm, steps_per_update=args.steps_per_update,
        batch_size=args.batch_size, target_kl=args.target_kl, learning_rate=args.critic_lr,
        log_std_init=args.log_std_init, reward_scale=args.reward_scale, z_norm_steps=args.z_norm_steps,
        completion_credit=args.completion_credit, hole_noise_mm=args.hole_noise_mm, box_range_mm=args.box_range_mm,
        with_proprio=args.with_proprio, with_hole_estimate=args.with_hole_estimate, shaping=args.shaping,
        hole_memory=args.hole_memory, without_z=args.without_z, with_ft=args.with_ft,
        z_components=args.z_components, contact_steps=args.contact_steps is not None,
        contact_form=args.contact_steps or "seconds",
        privileged_without=tuple(p for p in (args.privileged_without or "").split(",") if p),
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes, threads=args.threads, device=args.device,
        vec_env=args.vec_env)
    result = train_policy(args.encoder, args.out, config, resume=args.resume, progress=not args.quiet)
    m = result["metrics"] or {}
    print(f"trained {result['updates']} TRPO updates, {result['episodes']} episodes, {result['timesteps']} steps "
          f"({m.get('steps_per_s', 0):.0f} steps/s in the last update); recent reward "
          f"{m.get('recent_reward_percent') or 0:.1f}% of max, completion {m.get('recent_completion_rate') or 0:.2f}")
    ev = result.get("last_eval")
    if ev:
        d, s = ev["deterministic"], ev["stochastic"]
        print(f"eval after {ev['episodes']} episodes: deterministic completion {d['completion_rate']:.2f}, reward "
              f"{d['reward_percent_mean']:.1f}%; stochastic completion {s['completion_rate']:.2f}, reward "
              f"{s['reward_percent_mean']:.1f}%")
    print(f"policy in {result['out_dir']}")
    return {"command": "train-policy", "out": result["out_dir"], "updates": result["updates"],
            "episodes": result["episodes"], "timesteps": result["timesteps"], "metrics": m,
            "last_eval": ev, "encoder": result["encoder"], "peg": args.peg, "image_size": image_size,
            "seed": args.seed, "files": result["files"], "seconds": result["seconds"]}


def cmd_bench_policy(args) -> dict[str, Any]:
    from vtrl.bench import bench_policy

    result = bench_policy(args.encoder, peg=args.peg, image_size=args.image_size, envs=args.envs, steps=args.steps,
                          repeats=args.repeats, seed=args.seed, max_steps=args.max_steps, threads=args.threads,
                          vec_env=args.vec_env, fastest_bare=args.fastest_bare, device=args.device)
    what = "privileged state" if result["encoder"] is None else f"frozen encoder {result['encoder']}"
    batched = result.get("features_ms_per_obs_batched")
    print(f"bare env    {result['env_steps_per_s']:8.1f} steps/s  ({args.peg}, {result['image_size']} px, "
          f"{args.envs} env{'s' if args.envs > 1 else ''} in a {result['vec_env']} VecEnv, random actions; "
          f"the TRPO loop on {result['device']})")
    print(f"TRPO loop   {result['trpo_steps_per_s']:8.1f} steps/s  ({what}; rollout "
          f"{result['rollout_steps_per_s']:.1f} steps/s, update {result['update_seconds']:.2f} s per "
          f"{result['steps_per_run']} steps; features {result['features_ms_per_obs']:.2f} ms/obs one at a time"
          + (f", {batched:.2f} in batches of {result['features_batch']}" if batched is not None else "") + ")")
    print(f"TRPO loop / bare env: {result['ratio']:.3f} (target >= {result['target_ratio']})")
    layouts = result.get("bare_steps_per_s_by_layout") or {}
    if len(layouts) > 1:
        print("bare env by layout (envs, VecEnv): " + ", ".join(f"{k} {v:.1f}" for k, v in layouts.items())
              + " steps/s")
        print(f"TRPO loop / the fastest bare env ({result['fastest_bare_layout']}, "
              f"{result['fastest_bare_steps_per_s']:.1f} steps/s): {result['ratio_to_fastest_bare']:.3f} "
              f"(target >= {result['target_ratio_to_fastest_bare']})")
    if result.get("encoder_mflop_per_obs"):
        print(f"encoder: {result['encoder_mflop_per_obs']:.1f} MFLOP per observation, "
              f"{result['encoder_ms_per_obs_at_matmul_rate']:.2f} ms at this core's dense rate "
              f"({result['matmul_gflop_per_s']:.1f} GFLOP/s at {result['threads']} thread"
              f"{'s' if result['threads'] > 1 else ''})")
    result["command"] = "bench policy"
    return result


def cmd_bench_gpu(args) -> dict[str, Any]:
    import sys

    from vtrl.bench import bench_gpu

    result = bench_gpu(args.encoder, devices=("cpu", args.device), batch_size=args.batch_size,
                       image_size=args.image_size, steps=args.steps, repeats=args.repeats,
                       policy_steps=args.policy_steps, envs=args.envs, max_steps=args.max_steps, threads=args.threads,
                       progress=None if args.quiet else (lambda m: print(m, file=sys.stderr)))
    cpu, gpu = result["devices"]  # as torch names them ("auto" resolved)
    print(f"{result['host']['gpu']} beside this machine's CPU ({result['cores']} cores, {result['threads']} torch "
          f"threads), one run:")
    print(f"representation training, batch {result['batch_size']}, {result['image_size']} px (samples/s):")
    for name in ("reference", "vt_default_nchw", "vt_channels_last"):
        c, g = (result["training"][d]["samples_per_s"][name] for d in (cpu, gpu))
        print(f"  {name:18} {cpu} {c:8.1f}   {gpu} {g:8.1f}   ({g / c:.1f}x)")
    print(f"TRPO loop (steps/s; encoder: {result['encoder']}):")
    for layout, r in result["policy_loop"].items():
        print(f"  {layout:18} {r['trpo_steps_per_s']:8.1f}   (bare env in the same layout {r['env_steps_per_s']:.1f}; "
              f"{result['policy_loop_vs_first'][layout]:.2f}x the first row)")
    return result


def cmd_compare(args) -> dict[str, Any]:
    from pathlib import Path

    from vtrl.experiments import compare

    result = compare(args.run_dir, args.out, probe=args.probe, spec=args.spec)
    for a in result["arms"]:
        ev = a.get("eval") or {}
        print(f"{a['stage']:<14} {a['representation']:<40} train reward {a['train_last50_reward_percent'] or 0:5.1f}%  "
              + (f"eval completed {ev['completed']}/{ev['episodes']}, reward {ev['reward_percent_mean']:.1f}%"
                 if ev else "not evaluated"))
    print(f"wrote {', '.join(str(Path(args.out) / f) for f in result['files'])}")
    return result


def cmd_probe(args) -> dict[str, Any]:
    from pipelines.stages import ProbeConfig
    from vtrl.policy import resolve_encoder
    from vtrl.probe import format_probe, probe_encoder

    ProbeConfig(episodes=args.episodes, steps=args.steps, seed=args.seed, peg=args.peg)  # the checks, named
    directory, _ = resolve_encoder(args.encoder)
    if directory is None:
        raise ValueError(f"--encoder {args.encoder!r}: the probe needs a representation checkpoint (a folder from "
                         f"`vt train-repr`, a policy's encoder/ copy or NAME@VERSION of the model store)")
    policy = None
    if args.policy is not None:
        policy = Path(args.policy).expanduser()
        if not (policy / "checkpoint.json").is_file():
            raise ValueError(f"--policy {args.policy}: not a trained policy (no checkpoint.json); give a folder "
                             f"from `vt train-policy --out`")
    result = probe_encoder(directory, episodes=args.episodes, steps=args.steps, seed=args.seed, peg=args.peg,
                           progress=not args.quiet, policy=policy)
    print(format_probe(result))
    result.update(command="probe", encoder=args.encoder)
    return result


def register(subparsers, common: argparse.ArgumentParser, bench_subparsers=None) -> None:
    """Add `train-policy` (and, given the bench subparsers, `bench policy`) to the `vt` parser."""
    from vtdata.cell.shapes import PEG_SHAPES
    from vtrl.encoded_env import PRIVILEGED_LAYOUT, VEC_ENVS

    def peg(text: str) -> str:
        if text not in PEG_SHAPES:
            raise argparse.ArgumentTypeError(f"unknown peg {text!r}; choose from: {', '.join(PEG_SHAPES)}")
        return text

    p = subparsers.add_parser("train-policy", parents=[common], formatter_class=argparse.RawDescriptionHelpFormatter,
                              description=TRAIN_DESCRIPTION, help="train a TRPO policy on a frozen representation")
    p.add_argument("--encoder", required=True, metavar="MODEL|none|end-to-end",
                   help="representation checkpoint directory (`vt train-repr --out`), NAME@VERSION of the local "
                        "model store, none (privileged state: the upper bound) or end-to-end (the "
                        "representation's architecture, untrained, learned by TRPO with the policy: the paper's "
                        "comparison; slow, minutes per update on a CPU)")
    p.add_argument("--peg", type=peg, default="square", help=f"one of {', '.join(PEG_SHAPES)} (default: square)")
    p.add_argument("--episodes", type=positive_int, required=True,
                   help="training episodes (whole updates run until at least this many finished)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed (default: 0)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--envs", type=positive_int, default=1,
                   help="environments (default: 1)")
    p.add_argument("--vec-env", choices=VEC_ENVS, default="subproc",
                   help="with --envs > 1: subproc (one process per env, each with its own encoder copy; default) "
                        "or dummy (all envs in this process, their observations encoded in two batches on a second "
                        "thread, the first while the second half simulates; vt bench policy shows which is faster "
                        "on your machine)")
    p.add_argument("--max-steps", type=positive_int, default=500, help="episode time limit, 20 Hz steps (default: 500)")
    p.add_argument("--image-size", type=positive_int, default=None,
                   help="cell image pixels (default: the encoder's; must equal it; none: 32)")
    p.add_argument("--clearance-mm", type=number, default=2.0, help="hole clearance (default: 2.0)")
    p.add_argument("--steps-per-update", type=positive_int, default=2048, help="env steps per TRPO update (default: 2048)")
    p.add_argument("--batch-size", type=positive_int, default=128, help="critic minibatch (default: 128)")
    p.add_argument("--target-kl", type=number, default=0.01, help="TRPO trust region (default: 0.01)")
    p.add_argument("--critic-lr", type=number, default=1e-3, help="critic Adam learning rate (default: 1e-3)")
    p.add_argument("--log-std-init", type=number, default=-0.5,
                   help="initial log std of the Gaussian policy, actions in [-1, 1] (default: -0.5)")
    p.add_argument("--no-completion-credit", dest="completion_credit", action="store_false",
                   help="train on the cell's reward as it is: completing pays 10 once and ends the episode, which "
                        "makes stopping short of the bottom the better policy (by default, completing also pays the "
                        "discounted reward of staying at the bottom until the time limit)")
    p.add_argument("--reward-scale", type=number, default=0.1,
                   help="reward multiplier for learning only (reported figures unscaled; default: 0.1)")
    p.add_argument("--privileged-without", default="", metavar="PART[,PART...]",
                   help="with --encoder none: leave these parts of the privileged state out (a control; e.g. "
                        "peg_in_hole: everything but where the hole is); parts: "
                        + ", ".join(name for name, _, _ in PRIVILEGED_LAYOUT))
    p.add_argument("--shaping", type=number, default=0.0, metavar="K",
                   help="potential-based shaping for learning: each step adds gamma Phi(s') - Phi(s), Phi = -K x the "
                        "tip's distance in m to the hole's bottom (the optimal policy is unchanged; default: 0)")
    p.add_argument("--with-proprio", action="store_true",
                   help="with a frozen encoder: the policy sees z and the raw proprioception (the tip's exact pose and "
                        "velocity) beside it")
    p.add_argument("--with-hole-estimate", action="store_true",
                   help="with a frozen encoder trained with --hole-weight: the policy also sees the encoder's own "
                        "estimate of where the hole is relative to the tip (its hole head on z)")
    p.add_argument("--hole-memory", action="store_true",
                   help="with --with-hole-estimate: that estimate remembered over the episode - the mean, over the "
                        "episode's frames so far without F/T contact, of where the estimate puts the hole in the "
                        "world (tip + offset), minus the tip's current position")
    p.add_argument("--with-ft", action="store_true",
                   help="with a frozen encoder: the policy also sees the mean of the F/T window (6 numbers, the "
                        "wrist sensor's force and torque) beside z, standardized with it")
    p.add_argument("--z-components", type=non_negative_int, default=0, metavar="K",
                   help="with a frozen encoder: the policy sees z's K leading principal components instead of all "
                        "of z (fitted, with z's standardization, on the --z-norm-steps frames of random actions); "
                        "0 (default): all of z")
    p.add_argument("--contact-steps", nargs="?", const="seconds", default=None, choices=CONTACT_FORMS,
                   metavar="FORM",
                   help="with a frozen encoder: the policy also sees how long it has pressed - the frames in a row "
                        "so far in which the wrist F/T sensor detects contact. FORM 'seconds' (the default): in "
                        "seconds, not standardized, capped at 10 s; 'bounded': 1 - exp(-seconds), in [0, 1). A short "
                        "history: a deterministic policy pressing beside the hole no longer sees the same "
                        "observation each step")
    p.add_argument("--without-z", action="store_true",
                   help="with --with-proprio, --with-ft and/or --with-hole-estimate: the policy sees only those, not z itself "
                        "(a control: what z's own dimensions add to a policy that has the estimate)")
    p.add_argument("--hole-noise-mm", type=number, default=0.0, metavar="MM",
                   help="with --encoder none: the hole's position is known to within an error drawn per episode, "
                        "MM standard deviation per horizontal axis (how much error touch can make up for; "
                        "default: 0)")
    p.add_argument("--box-range-mm", type=number, default=None, metavar="MM",
                   help="box placements within +-MM of the centre of the cell's range, both axes (0: a fixed box; "
                        "default: the cell's 120 x 240 mm)")
    p.add_argument("--z-norm-steps", type=non_negative_int, default=1000,
                   help="random-action env steps whose z standardize the policy's input per dimension (default: "
                        "1000; 0: raw z)")
    p.add_argument("--eval-every", type=non_negative_int, default=0,
                   help="evaluate every this many training episodes (default 0: a tenth of --episodes)")
    p.add_argument("--eval-episodes", type=non_negative_int, default=5,
                   help="episodes per evaluation, deterministic and stochastic each (default: 5; 0: none)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: 1)")
    p.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    p.add_argument("--resume", action="store_true", help="continue the policy in --out")
    p.set_defaults(func=cmd_train_policy)

    c = subparsers.add_parser("compare", parents=[common], formatter_class=argparse.RawDescriptionHelpFormatter,
                              help="table and plots of the policies of an experiment run (vt run)",
                              description="Collect the policy arms of a `vt run` work directory (every train-policy "
                                          "stage, its representation's held-out figures and its evaluation) into "
                                          "comparison.md / comparison.json, training_curves.png and outcomes.png.",
                              epilog="example:\n  vt run ablation-modalities\n"
                                     "  vt compare runs/ablation-modalities --out results/ablation\n"
                                     "  vt run robustness --workdir runs/ablation-modalities   # shares its stages\n"
                                     "  vt compare runs/ablation-modalities --spec robustness --out results/robustness")
    c.add_argument("run_dir", help="the --workdir of a `vt run` (e.g. runs/ablation-modalities)")
    c.add_argument("--out", required=True, help="folder for comparison.md, comparison.json and the plots")
    c.add_argument("--spec", default=None, metavar="SPEC",
                   help="tabulate this spec's stages (a spec file or a shipped spec's name; default: the spec that "
                        "ran last in RUN_DIR, since two specs may share a work directory)")
    c.add_argument("--probe", action="store_true",
                   help="also probe each frozen representation without a probe stage in the run (vt probe's "
                        "defaults: 300 fresh placements, linear and MLP, about a minute each)")
    c.set_defaults(func=cmd_compare)

    pr = subparsers.add_parser("probe", parents=[common], formatter_class=argparse.RawDescriptionHelpFormatter,
                               help="how well a frozen representation says where the hole is (before any RL)",
                               description="Fresh short episodes, each its own box placement (random and heuristic "
                                           "policy in turn); z of every frame and the tip's position in the hole "
                                           "frame (simulator truth, for this measurement only). Linear (ridge) and "
                                           "MLP probes are fitted on 70 % of the episodes and scored on the others: "
                                           "R2 and error in mm per axis, and the horizontal error a policy must "
                                           "close by touch, next to predicting the mean.",
                               epilog="example:\n  vt probe --encoder runs/repr --episodes 300 --json")
    pr.add_argument("--encoder", required=True, metavar="MODEL",
                    help="representation checkpoint directory (or a policy's encoder/ copy) or NAME@VERSION")
    pr.add_argument("--episodes", type=positive_int, default=300, help="fresh placements (default: 300)")
    pr.add_argument("--steps", type=positive_int, default=40, help="steps per episode at most (default: 40)")
    pr.add_argument("--seed", type=non_negative_int, default=99, help="episode seed (default: 99)")
    pr.add_argument("--peg", type=peg, default="square")
    pr.add_argument("--policy", default=None, metavar="DIR",
                    help="a trained policy (vt train-policy --out) drives the episodes, deterministic, instead of the "
                         "random and heuristic policies: the probe on the states that policy visits (give --encoder "
                         "DIR/encoder and --steps of its episodes, e.g. 200)")
    pr.set_defaults(func=cmd_probe)

    if bench_subparsers is None:
        return
    b = bench_subparsers.add_parser("policy", parents=[common], description=BENCH_DESCRIPTION,
                                    help="TRPO loop steps/s with the frozen encoder vs the bare env")
    b.add_argument("--encoder", default="none", metavar="MODEL|none",
                   help="representation checkpoint directory or NAME@VERSION, or none (default: none)")
    b.add_argument("--peg", type=peg, default="square")
    b.add_argument("--image-size", type=positive_int, default=None, help="default: the encoder's (none: 128)")
    b.add_argument("--envs", type=positive_int, default=1, help="environments on each side (default: 1)")
    b.add_argument("--vec-env", choices=VEC_ENVS, default="subproc",
                   help="with --envs > 1: subproc (a process per env), dummy (all in this one) or grouped (a "
                        "process per core, each encoding its envs as one batch), on both sides (default: subproc)")
    b.add_argument("--no-fastest-bare", dest="fastest_bare", action="store_false",
                   help="skip timing the other bare-env layouts (one in-process env, one subprocess env per core, "
                        "two envs per core grouped) for the fastest bare env")
    b.add_argument("--steps", type=positive_int, default=1024, help="env steps per timed run (default: 1024)")
    b.add_argument("--repeats", type=positive_int, default=3, help="timed runs of each side (default: 3)")
    b.add_argument("--max-steps", type=positive_int, default=500)
    b.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: 1)")
    b.add_argument("--seed", type=non_negative_int, default=0)
    b.add_argument("--device", default="cpu", metavar="DEVICE",
                   help="cpu (default), cuda, cuda:N or auto: where the policy, its update and the in-process "
                        "encoder run")
    b.set_defaults(func=cmd_bench_policy)

    g = bench_subparsers.add_parser("gpu", parents=[common], description=BENCH_GPU_DESCRIPTION,
                                    help="the GPU script: training and TRPO-loop speed on the GPU beside the CPU")
    g.add_argument("--encoder", default=None, metavar="MODEL",
                   help="representation checkpoint for the TRPO loop (default: one trained here for one epoch)")
    g.add_argument("--device", default="cuda", metavar="DEVICE", help="the GPU (default: cuda)")
    g.add_argument("--batch-size", type=positive_int, default=64)
    g.add_argument("--image-size", type=positive_int, default=128)
    g.add_argument("--steps", type=positive_int, default=8, help="training steps per timed run (default: 8)")
    g.add_argument("--repeats", type=positive_int, default=3, help="timed runs of each side (default: 3)")
    g.add_argument("--policy-steps", type=positive_int, default=1024,
                   help="env steps per timed TRPO-loop run (default: 1024)")
    g.add_argument("--envs", type=positive_int, default=8, help="envs in the one-process TRPO loop (default: 8)")
    g.add_argument("--max-steps", type=positive_int, default=200)
    g.add_argument("--threads", type=positive_int, default=None,
                   help="torch threads on the CPU sides (default: all usable cores)")
    g.set_defaults(func=cmd_bench_gpu)
