# Touch beyond the wrist (issue: tactile pads as a modality): F/T vs tactile vs both, square peg, with the
# reduced budget of the modality ablation (ablation-modalities.yaml: same collection size, representation
# and TRPO settings). One dataset collected with tactile pads (16 x 16 taxels a pad); three
# representations that all see rgb, depth and proprioception and differ in touch - the wrist F/T window,
# the two tactile pads, or both; a TRPO policy on each, all evaluated on the same 20 episodes.
# About 60 minutes on a 2-core CPU.
#   vt run tactile
#   vt compare runs/tactile --out results/tactile
name: tactile
description: >-
  F/T vs tactile vs both on the square peg: one dataset with tactile pads (60 episodes, mixed policy,
  three pegs, 64 px), three representations (vision + proprio + F/T / tactile / both), a TRPO policy on
  each with the ablation's budget, all evaluated on the same 20 episodes.
stages:
  - name: collect
    config:
      policy: mixed
      pegs: [square, round, triangle]
      episodes: 60
      seed: 0
      max_steps: 150
      image_size: 64
      tactile: true
      tactile_size: [16, 16]
    runtime: {workers: 2}
  - name: label
    config:
      alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}
  - name: validate
  - name: push
  - name: repr-ft
    kind: train-repr
    inputs: {dataset: push}
    config: &repr
      epochs: 10
      batch_size: 32
      lr: 0.0003
      val_fraction: 0.2
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio]}
  - name: repr-tactile
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, tactile, proprio]}
  - name: repr-both
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, tactile, proprio]}
  - name: eval-repr-ft
    kind: eval-repr
    inputs: {model: repr-ft, dataset: push}
  - name: eval-repr-tactile
    kind: eval-repr
    inputs: {model: repr-tactile, dataset: push}
  - name: eval-repr-both
    kind: eval-repr
    inputs: {model: repr-both, dataset: push}
  - name: pol-ft
    kind: train-policy
    inputs: {model: repr-ft}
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
  - name: pol-tactile
    kind: train-policy
    inputs: {model: repr-tactile}
    config: *policy
  - name: pol-both
    kind: train-policy
    inputs: {model: repr-both}
    config: *policy
  - name: eval-ft
    kind: eval
    inputs: {policy: pol-ft}
    config: &eval {episodes: 20, seed: 0}
    runtime: {workers: 2}
  - name: eval-tactile
    kind: eval
    inputs: {policy: pol-tactile}
    config: *eval
    runtime: {workers: 2}
  - name: eval-both
    kind: eval
    inputs: {policy: pol-both}
    config: *eval
    runtime: {workers: 2}
