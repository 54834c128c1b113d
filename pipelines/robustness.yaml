# Robustness (the paper's qualitative tests, here counted): the square-peg policy on the full
# representation, evaluated as trained, with the camera blacked out for steps 40-80, and with a 30 N
# sideways push on the arm at step 60; the privileged-state policy (no representation) next to it.
# Its stages up to pol-all / pol-none are the ablation's (same names, same configs, so the same
# fingerprints): run in the ablation's work directory it reuses them and only evaluates (about 3 minutes
# here); alone it trains them first (about 25 minutes on this 2-core CPU).
#   vt run robustness --workdir runs/ablation-modalities     # after vt run ablation-modalities
#   vt run robustness                                        # standalone
#   vt compare runs/robustness --out results/robustness
# The paper's budget: the --set overrides listed in ablation-modalities.yaml, for collect, repr-all, pol-*.
name: robustness
description: >-
  Square-peg policies on the full representation and on the privileged state, evaluated as trained,
  with the camera occluded (steps 40-80) and after a 30 N sideways push on the arm (step 60).
stages:
  - name: collect
    config:
      policy: mixed
      pegs: [square, round, triangle]
      episodes: 60
      seed: 0
      max_steps: 150
      image_size: 64
    runtime: {workers: 2}
  - name: label
    config:
      alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}
  - name: validate
  - name: push
    config: {name: ablation-modalities}   # the ablation's dataset, published under its name
  - name: repr-all
    kind: train-repr
    inputs: {dataset: push}
    config:
      epochs: 10
      batch_size: 32
      lr: 0.0003
      val_fraction: 0.2
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio]}
  - name: pol-all
    kind: train-policy
    inputs: {model: repr-all}
    config: &policy
      peg: square
      episodes: 400
      max_steps: 200
      seed: 0
      envs: 2
      image_size: 64
      steps_per_update: 2048
      eval_every: 100
      eval_episodes: 5
  - name: pol-none
    kind: train-policy
    inputs: {model: none}
    config: *policy
  - name: eval-all
    kind: eval
    inputs: {policy: pol-all}
    config: {episodes: 20, seed: 0}
    runtime: {workers: 2}
  - name: eval-all-occluded
    kind: eval
    inputs: {policy: pol-all}
    config: {episodes: 20, seed: 0, occlude: [40, 80]}
    runtime: {workers: 2}
  - name: eval-all-pushed
    kind: eval
    inputs: {policy: pol-all}
    config: {episodes: 20, seed: 0, push_step: 60, push_force_n: 30.0}
    runtime: {workers: 2}
  - name: eval-none
    kind: eval
    inputs: {policy: pol-none}
    config: {episodes: 20, seed: 0}
    runtime: {workers: 2}
  - name: eval-none-pushed
    kind: eval
    inputs: {policy: pol-none}
    config: {episodes: 20, seed: 0, push_step: 60, push_force_n: 30.0}
    runtime: {workers: 2}
