# Modality ablation (the paper's Fig. 6 question, on the representation): one dataset, three
# representations - all modalities / vision only (rgb, depth) / haptics only (ft, proprio) - each
# trained with the same settings (the &train anchor) and evaluated on the same held-out episodes.
# About an hour on a 2-core CPU (the two image models take most of it).
#   vt run ablation-modalities
#   vt run ablation-modalities --only repr-vision --set repr-vision.epochs=20
name: ablation-modalities
description: >-
  Modality ablation: representations with all modalities, with rgb+depth and with ft+proprio, trained
  identically on one dataset (40 episodes, mixed policy, three pegs, 64 px) and evaluated on its
  held-out episodes.
stages:
  - name: collect
    config:
      policy: mixed
      pegs: [square, round, triangle]
      episodes: 40
      seed: 0
      max_steps: 150
      image_size: 64
    runtime: {workers: 2}
  - name: validate
  - name: push
  - name: repr-all
    kind: train-repr
    inputs: {dataset: push}
    config: &train
      epochs: 10
      batch_size: 32
      val_fraction: 0.2
      model: {image_size: 64, z_dim: 64, modalities: [rgb, depth, ft, proprio]}
  - name: repr-vision
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *train
      model: {image_size: 64, z_dim: 64, modalities: [rgb, depth]}
  - name: repr-haptic
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *train
      model: {image_size: 64, z_dim: 64, modalities: [ft, proprio]}
  - name: eval-all
    kind: eval-repr
    inputs: {model: repr-all, dataset: push}
  - name: eval-vision
    kind: eval-repr
    inputs: {model: repr-vision, dataset: push}
  - name: eval-haptic
    kind: eval-repr
    inputs: {model: repr-haptic, dataset: push}
