# Modality ablation (the paper's Fig. 9, square peg), reduced budget for a 2-core CPU (45 minutes here):
# one dataset; three representations - all modalities / vision only (rgb, depth) / haptics only (ft,
# proprio) - trained identically (the &repr anchor) and evaluated on the same held-out episodes; a TRPO
# policy on each frozen representation and one on no representation at all (the privileged-state
# baseline, `--encoder none`), all with the same TRPO budget (the &policy anchor), each evaluated on the
# same 20 episodes.
#   vt run ablation-modalities
#   vt compare runs/ablation-modalities --out results/ablation     # table + training curves + outcomes
# The paper's budget (GPU workstation): collect.episodes 800 x max_steps 125 (100k frames), repr epochs 20,
# policies 1,200 episodes of max_steps 500:
#   vt run ablation-modalities --workdir runs/ablation-paper --set collect.episodes=800 \
#     --set collect.max_steps=125 --set repr-all.epochs=20 --set repr-vision.epochs=20 \
#     --set repr-haptic.epochs=20 --set pol-all.episodes=1200 --set pol-all.max_steps=500 ... (each pol-*)
name: ablation-modalities
description: >-
  Modality ablation on the square peg: representations with all modalities, with rgb+depth and with
  ft+proprio, trained identically on one dataset (60 episodes, mixed policy, three pegs, 64 px), a TRPO
  policy on each (and on the privileged state, no representation) with the same budget, all evaluated on
  the same 20 episodes.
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
  - name: repr-all
    kind: train-repr
    inputs: {dataset: push}
    config: &repr
      epochs: 10
      batch_size: 32
      lr: 0.0003
      val_fraction: 0.2
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio]}
  - name: repr-vision
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth]}
  - name: repr-haptic
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [ft, proprio]}
  - name: eval-repr-all
    kind: eval-repr
    inputs: {model: repr-all, dataset: push}
  - name: eval-repr-vision
    kind: eval-repr
    inputs: {model: repr-vision, dataset: push}
  - name: eval-repr-haptic
    kind: eval-repr
    inputs: {model: repr-haptic, dataset: push}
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
  - name: pol-vision
    kind: train-policy
    inputs: {model: repr-vision}
    config: *policy
  - name: pol-haptic
    kind: train-policy
    inputs: {model: repr-haptic}
    config: *policy
  - name: pol-none
    kind: train-policy
    inputs: {model: none}
    config: *policy
  - name: eval-all
    kind: eval
    inputs: {policy: pol-all}
    config: &eval {episodes: 20, seed: 0}
    runtime: {workers: 2}
  - name: eval-vision
    kind: eval
    inputs: {policy: pol-vision}
    config: *eval
    runtime: {workers: 2}
  - name: eval-haptic
    kind: eval
    inputs: {policy: pol-haptic}
    config: *eval
    runtime: {workers: 2}
  - name: eval-none
    kind: eval
    inputs: {policy: pol-none}
    config: *eval
    runtime: {workers: 2}
