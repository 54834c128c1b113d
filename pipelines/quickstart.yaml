# The whole pipeline, small: under 10 minutes on a 2-core laptop CPU (3.3 minutes on a free 2-core
# cloud VM).
#   vt run pipelines/quickstart.yaml            # run it; a second run skips every stage
#   vt run quickstart --dry-run --set collect.seed=1   # what a change would rerun
#   vt lineage runs/quickstart                  # the chain back to the dataset and its collection seed
# Work directory: runs/quickstart (--workdir); the dataset is published to the local store ($VT_HOME,
# default ~/.cache/vt) as quickstart@fp-<12 hex of the push stage's fingerprint>.
name: quickstart
description: >-
  The whole pipeline on a laptop CPU: 24 episodes of the mixed scripted policy on two pegs at 64 px,
  relabelled, validated and published to the local store; an 8-epoch representation with all four
  modalities, evaluated on the held-out episodes; a short TRPO policy on top of it, evaluated in the cell.
stages:
  - name: collect                 # config: vt collect's CollectConfig
    config:
      policy: mixed
      pegs: [square, round]
      episodes: 24
      seed: 0
      max_steps: 100
      image_size: 64
    runtime: {workers: 2}         # how, not what: never fingerprinted
  - name: label                   # ContactParams / AlignmentParams, as `vt label`
    config:
      contact: {on_force: 2.0, off_force: 1.0}
      alignment: {min_shift: 2, max_shift: 10}
  - name: validate                # `vt validate` (+ `vt inspect` figures); fails the run if a check fails
    config: {max_pairs: 32}
  - name: push                    # the local store: quickstart@fp-<12 hex>
  - name: train-repr              # TrainConfig with model: ModelConfig, as `vt train-repr`
    config:
      epochs: 8
      batch_size: 32
      lr: 0.0003
      val_fraction: 0.25
      model: {image_size: 64, z_dim: 64}
    runtime: {device: cpu}
  - name: eval-repr               # held-out episodes of the pushed dataset
  - name: train-policy            # PolicyConfig, as `vt train-policy`; image_size: the encoder's
    config:
      peg: square
      episodes: 50
      max_steps: 100
      steps_per_update: 512
      batch_size: 64
      eval_episodes: 2
  - name: eval                    # the learned policy in the cell, as `vt eval --policy DIR`
    config: {episodes: 10, seed: 0}
    runtime: {workers: 2}
