# The paper's budget (Lee et al., ICRA 2019): 100k states, a 20-epoch representation at 128 px, TRPO.
# For a GPU workstation: collection is CPU-bound (set collect.runtime.workers to the cores you have),
# training runs on the GPU.
#   vt run paper
#   vt run paper --set collect.runtime.workers=32 --set train-repr.runtime.device=cuda:1
name: paper
description: >-
  The paper's budget: 400 episodes x 250 steps (100k states) of the mixed scripted policy on every peg at
  128 px; the representation with all four modalities (PoE fusion, z = 128) for 20 epochs on a GPU; a
  TRPO policy on the frozen representation (1000 episodes of at most 500 steps, 8 environments) and its
  evaluation on 100 episodes.
stages:
  - name: collect
    config:
      policy: mixed
      pegs: [square, round, triangle, semicircle, hexagon]
      episodes: 400
      seed: 0
      max_steps: 250
      image_size: 128
    runtime: {workers: 16}
  - name: validate
  - name: push
  - name: train-repr
    config:
      epochs: 20
      batch_size: 64
      lr: 0.0001
      val_fraction: 0.2
      model: {image_size: 128, z_dim: 128, fusion: poe}
      num_workers: 4
    runtime: {device: auto}
  - name: eval-repr
  - name: train-policy            # the paper's simulation study: TRPO on the frozen representation
    config:
      peg: square
      episodes: 1000
      max_steps: 500
      envs: 8
      steps_per_update: 4096
      eval_episodes: 10
  - name: eval
    config: {episodes: 100, seed: 0}
    runtime: {workers: 8}
