# vt's touch target (an addition to the paper's objectives): the ablation found that z trained on flow,
# contact and alignment does not say where the hole is (linear probe R^2 of the tip's lateral offset from
# the hole <= 0, results/ablation) and that the privileged policy without the hole's position learns as
# little as the representation policies. Here one more self-supervised head on z predicts where the tip
# will first touch from now on (vtdata.loader.touch_targets: from the robot's own tip positions and F/T
# contact labels, no simulator ground truth); everything else as the ablation's full model.
# Its dataset, repr-all, pol-all and pol-none stages are the ablation's (same names and configs): run in the
# ablation's work directory it trains only repr-touch and pol-touch (about 20 minutes on this 2-core CPU).
#   vt run touch --workdir runs/ablation-modalities     # after vt run ablation-modalities
#   vt compare runs/ablation-modalities --out results/touch --probe
name: touch
description: >-
  The ablation's full model with and without vt's hindsight touch target, a TRPO policy on each and on the
  privileged state, all on the square peg with the same budget and evaluation.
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
    config: &repr
      epochs: 10
      batch_size: 32
      lr: 0.0003
      val_fraction: 0.2
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio]}
  - name: repr-touch
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], touch_weight: 1.0}
  - name: eval-repr-all
    kind: eval-repr
    inputs: {model: repr-all, dataset: push}
  - name: eval-repr-touch
    kind: eval-repr
    inputs: {model: repr-touch, dataset: push}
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
  - name: pol-touch
    kind: train-policy
    inputs: {model: repr-touch}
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
  - name: eval-touch
    kind: eval
    inputs: {policy: pol-touch}
    config: *eval
    runtime: {workers: 2}
  - name: eval-none
    kind: eval
    inputs: {policy: pol-none}
    config: *eval
    runtime: {workers: 2}
