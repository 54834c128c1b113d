# Transfer (the paper's section on peg geometry): a representation and a policy trained on the triangle
# peg, evaluated on the unseen pegs; then a new policy on the square peg with the triangle data's
# representation kept frozen. Reduced budget for a 2-core CPU (about 2 hours, mostly the two TRPO runs);
# the paper's budget: 100k frames, 20 epochs, 1.2k episodes of 500 steps (see paper.yaml).
#   vt run transfer
#   vt run transfer --dry-run --set policy-triangle.episodes=1200
name: transfer
description: >-
  Representation and TRPO policy on the triangle peg, evaluated on square, round, semicircle and
  hexagon; a square-peg policy retrained on the frozen triangle representation.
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
    config: {epochs: 10, batch_size: 32, lr: 0.0003, model: {image_size: 64, z_dim: 128, fusion: concat}}
  - name: eval-repr
  - name: policy-triangle
    kind: train-policy
    inputs: {model: train-repr}
    config: {peg: triangle, episodes: 300, max_steps: 200, steps_per_update: 2048, eval_episodes: 5}
  - name: eval-triangle
    kind: eval
    inputs: {policy: policy-triangle}
    config: {episodes: 20, seed: 0}
    runtime: {workers: 2}
  - name: eval-unseen-pegs
    kind: eval
    inputs: {policy: policy-triangle}
    config: {episodes: 20, seed: 0, pegs: [square, round, semicircle, hexagon], cross_peg: true}
    runtime: {workers: 2}
  - name: policy-square-frozen-repr
    kind: train-policy
    inputs: {model: train-repr}
    config: {peg: square, episodes: 300, max_steps: 200, steps_per_update: 2048, eval_episodes: 5}
  - name: eval-square
    kind: eval
    inputs: {policy: policy-square-frozen-repr}
    config: {episodes: 20, seed: 0}
    runtime: {workers: 2}
