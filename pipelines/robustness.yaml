# Robustness (the paper's qualitative tests, here counted): the square-peg policy on the full
# representation, evaluated as trained, with the camera blacked out for 40 steps mid-episode, and with a
# 30 N sideways push on the arm. Reduced budget for a 2-core CPU (about 1.5 hours).
#   vt run robustness
name: robustness
description: >-
  A square-peg policy on the full representation under camera occlusion (steps 40-80 blacked out) and an
  arm push (30 N sideways at step 60), next to the unperturbed evaluation.
stages:
  - name: collect
    config: {policy: mixed, pegs: [square], episodes: 60, seed: 0, max_steps: 150, image_size: 64}
    runtime: {workers: 2}
  - name: label
    config:
      alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}
  - name: validate
  - name: push
  - name: train-repr
    config: {epochs: 10, batch_size: 32, lr: 0.0003, model: {image_size: 64, z_dim: 128, fusion: concat}}
  - name: train-policy
    config: {peg: square, episodes: 300, max_steps: 200, steps_per_update: 2048, eval_episodes: 5}
  - name: eval
    config: {episodes: 20, seed: 0}
    runtime: {workers: 2}
  - name: eval-occluded
    kind: eval
    inputs: {policy: train-policy}
    config: {episodes: 20, seed: 0, occlude: [40, 80]}
    runtime: {workers: 2}
  - name: eval-pushed
    kind: eval
    inputs: {policy: train-policy}
    config: {episodes: 20, seed: 0, push_step: 60, push_force_n: 30.0}
    runtime: {workers: 2}
