# Transfer (the paper's section on peg geometry): a representation and a policy trained on the triangle
# peg, evaluated on the unseen pegs; then a new policy on the hexagonal peg with the triangle data's
# representation kept frozen (the paper: 92 % -> 62 % on the unseen square peg; a new hexagon policy on the
# triangle representation 92 %). The privileged-state policy (no representation) is trained and
# transferred the same way, as the reference for what the TRPO budget can do. Reduced budget for a 2-core
# CPU (about 45 minutes here); the paper's budget: the --set overrides listed in ablation-modalities.yaml.
#   vt run transfer
#   vt compare runs/transfer --out results/transfer
name: transfer
description: >-
  Representation and TRPO policies on the triangle peg, evaluated on square, round, semicircle and
  hexagon; a hexagon-peg policy retrained on the frozen triangle representation; the privileged-state
  policy transferred the same way.
stages:
  - name: collect
    config: {policy: mixed, pegs: [triangle], episodes: 60, seed: 0, max_steps: 150, image_size: 64}
    runtime: {workers: 2}
  - name: label
    config:
      alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}
  - name: validate
  - name: push
  - name: train-repr
    config:
      epochs: 10
      batch_size: 32
      lr: 0.0003
      val_fraction: 0.2
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio]}
  - name: eval-repr
  - name: pol-triangle
    kind: train-policy
    inputs: {model: train-repr}
    config: &policy
      peg: triangle
      episodes: 400
      max_steps: 200
      seed: 0
      envs: 2
      image_size: 64
      steps_per_update: 2048
      eval_every: 100
      eval_episodes: 5
  - name: pol-none-triangle
    kind: train-policy
    inputs: {model: none}
    config: *policy
  - name: pol-hexagon-frozen-repr
    kind: train-policy
    inputs: {model: train-repr}
    config:
      <<: *policy
      peg: hexagon
  - name: eval-triangle
    kind: eval
    inputs: {policy: pol-triangle}
    config: &eval {episodes: 20, seed: 0}
    runtime: {workers: 2}
  - name: eval-unseen-pegs
    kind: eval
    inputs: {policy: pol-triangle}
    config: &unseen {episodes: 20, seed: 0, pegs: [square, round, semicircle, hexagon], cross_peg: true}
    runtime: {workers: 2}
  - name: eval-none-triangle
    kind: eval
    inputs: {policy: pol-none-triangle}
    config: *eval
    runtime: {workers: 2}
  - name: eval-none-unseen-pegs
    kind: eval
    inputs: {policy: pol-none-triangle}
    config: *unseen
    runtime: {workers: 2}
  - name: eval-hexagon
    kind: eval
    inputs: {policy: pol-hexagon-frozen-repr}
    config: *eval
    runtime: {workers: 2}
