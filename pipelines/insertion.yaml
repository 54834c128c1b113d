# Policies on the frozen representation insert the peg (issue: make z carry where the hole is).
#
# The ablation (results/ablation) found that no policy on a learned z inserts because z does not say where the
# hole is, and that the privileged policy inserted but never completed. This experiment changes, one at a
# time and each as a named option with its own row:
#   * the data: `explore` episodes (random motion for 0-80 steps, then the heuristic inserts), so every episode
#     is a new box placement that ends in the hole (400 placements against the ablation's 60), pressed on the
#     hole's floor for 5 steps (settle_steps), where the robot's own F/T contact marks the completion;
#   * the objective: vt's hindsight hole target (model.hole_weight): a head on z predicts where the robot's own
#     insertion of the episode ended, relative to the tip (vtdata.loader.hole_targets: tip positions, the F/T
#     contact label and the fixture's height; no simulator truth). The paper's model and objectives stay the
#     baseline row (repr-paper);
#   * the encoder: spatial-softmax keypoints in the image encoders (model.image_keypoints);
#   * RL: the completion credit (PolicyConfig.completion_credit) and the insertion reward's 2 mm depth
#     (RewardParams.insert_depth), without which the best policy stops short of the bottom or on the box top;
#     the policy's inputs (with_proprio: the raw proprioception beside z) and potential-based shaping towards
#     the hole's bottom (shaping), each its own row.
# The leading indicator (probe-*) runs before any RL: fresh placements, linear and MLP probes of the tip's
# position relative to the hole. Every policy is evaluated deterministically on the same 50 episodes of seed
# 1000, placements no collection or training episode used (they use seeds 0-2).
#
#   vt run insertion                                   # everything (hours on a 2-core CPU; resumable)
#   vt run insertion --upto probe-hole                 # one stage and what it needs
#   vt run insertion --only probe-hole                 # one stage (its inputs must be up to date)
#   vt compare runs/insertion --out results/insertion
#
# The paper's budget (a GPU workstation): 100k frames, 20 epochs, 1.2k episodes of 500 steps:
#   vt run insertion --workdir runs/insertion-paper --set collect.episodes=1100 --set collect.max_steps=250 \
#     --set 'repr-*.epochs=20' --set 'repr-*.runtime.device=cuda' \
#     --set 'pol-*.episodes=1200' --set 'pol-*.max_steps=500'
name: insertion
description: >-
  Square peg, 2 mm clearance, the cell's default box range: the paper's representation against vt's hindsight
  hole target (with and without image keypoints), probed for where the hole is on fresh placements, then TRPO
  policies on each frozen representation, on vision only and haptics only, and on the privileged state, over
  policy seeds, each evaluated on the same 50 unseen placements; the privileged policy's tolerance to an error
  in the hole's position; completion against the box's placement range.
stages:
  - name: collect
    config: &collect
      policy: explore
      pegs: [square]
      episodes: 400
      seed: 0
      max_steps: 200
      settle_steps: 5
      image_size: 64
    runtime: {workers: 2}
  - name: label
    config:
      alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}
  - name: validate
  - name: push

  # --- representations: the paper's, + the hole target, + keypoints; vision / haptics only with the target
  - name: repr-paper
    kind: train-repr
    inputs: {dataset: push}
    config: &repr
      epochs: 8
      batch_size: 64
      lr: 0.0003
      val_fraction: 0.1
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio]}
  - name: repr-hole
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0}
  - name: repr-hole-kp
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0,
              image_keypoints: 16}
  - name: repr-vision
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth], hole_weight: 1.0}
  - name: repr-haptic
    kind: train-repr
    inputs: {dataset: push}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [ft, proprio], hole_weight: 1.0}

  # --- the leading indicator, before any RL
  - {name: probe-paper, kind: probe, inputs: {model: repr-paper}, config: &probe {episodes: 300, steps: 40, seed: 99}}
  - {name: probe-hole, kind: probe, inputs: {model: repr-hole}, config: *probe}
  - {name: probe-hole-kp, kind: probe, inputs: {model: repr-hole-kp}, config: *probe}
  - {name: probe-vision, kind: probe, inputs: {model: repr-vision}, config: *probe}
  - {name: probe-haptic, kind: probe, inputs: {model: repr-haptic}, config: *probe}

  # --- policies: the privileged state (3 seeds), the hole-target representation (3 seeds), the others (1)
  - name: pol-priv-s0
    kind: train-policy
    inputs: {model: none}
    config: &policy
      peg: square
      episodes: 1000
      max_steps: 200
      seed: 0
      envs: 2
      vec_env: grouped  # speed only (not fingerprinted): each worker acts its env's whole rollout, 561 steps/s against 436 (subproc)
      image_size: 64
      steps_per_update: 2048
      eval_every: 200
      eval_episodes: 10
  - {name: pol-priv-s1, kind: train-policy, inputs: {model: none}, config: {<<: *policy, seed: 1}}
  - {name: pol-priv-s2, kind: train-policy, inputs: {model: none}, config: {<<: *policy, seed: 2}}
  - {name: pol-hole-s0, kind: train-policy, inputs: {model: repr-hole}, config: *policy}
  - {name: pol-hole-s1, kind: train-policy, inputs: {model: repr-hole}, config: {<<: *policy, seed: 1}}
  - {name: pol-hole-s2, kind: train-policy, inputs: {model: repr-hole}, config: {<<: *policy, seed: 2}}
  - {name: pol-paper-s0, kind: train-policy, inputs: {model: repr-paper}, config: *policy}
  - {name: pol-hole-kp-s0, kind: train-policy, inputs: {model: repr-hole-kp}, config: *policy}
  - {name: pol-vision-s0, kind: train-policy, inputs: {model: repr-vision}, config: *policy}
  - {name: pol-haptic-s0, kind: train-policy, inputs: {model: repr-haptic}, config: *policy}

  - {name: eval-priv-s0, kind: eval, inputs: {policy: pol-priv-s0}, config: &eval {episodes: 50, seed: 1000},
     runtime: &workers {workers: 2}}
  - {name: eval-priv-s1, kind: eval, inputs: {policy: pol-priv-s1}, config: *eval, runtime: *workers}
  - {name: eval-priv-s2, kind: eval, inputs: {policy: pol-priv-s2}, config: *eval, runtime: *workers}
  - {name: eval-hole-s0, kind: eval, inputs: {policy: pol-hole-s0}, config: *eval, runtime: *workers}
  - {name: eval-hole-s1, kind: eval, inputs: {policy: pol-hole-s1}, config: *eval, runtime: *workers}
  - {name: eval-hole-s2, kind: eval, inputs: {policy: pol-hole-s2}, config: *eval, runtime: *workers}
  - {name: eval-paper-s0, kind: eval, inputs: {policy: pol-paper-s0}, config: *eval, runtime: *workers}
  - {name: eval-hole-kp-s0, kind: eval, inputs: {policy: pol-hole-kp-s0}, config: *eval, runtime: *workers}
  - {name: eval-vision-s0, kind: eval, inputs: {policy: pol-vision-s0}, config: *eval, runtime: *workers}
  - {name: eval-haptic-s0, kind: eval, inputs: {policy: pol-haptic-s0}, config: *eval, runtime: *workers}

  # --- the policy sees the raw proprioception beside z (z carries the tip's position to about 1.6 mm)
  - {name: pol-hole-prop-s0, kind: train-policy, inputs: {model: repr-hole}, config: {<<: *policy, with_proprio: true}}
  - {name: pol-hole-prop-range0, kind: train-policy, inputs: {model: repr-hole},
     config: {<<: *policy, with_proprio: true, box_range_mm: 0}}
  - {name: eval-hole-prop-s0, kind: eval, inputs: {policy: pol-hole-prop-s0}, config: *eval, runtime: *workers}
  - {name: eval-hole-prop-range0, kind: eval, inputs: {policy: pol-hole-prop-range0}, config: *eval,
     runtime: *workers}

  # --- potential-based shaping towards the hole's bottom (learning only): the staged reward pays alignment the
  # same at any height, and the fixed-box policy on z hovers aligned 50 mm above the hole
  - {name: pol-hole-shape-range0, kind: train-policy, inputs: {model: repr-hole},
     config: {<<: *policy, shaping: 20.0, box_range_mm: 0}}
  - {name: pol-hole-shape-s0, kind: train-policy, inputs: {model: repr-hole}, config: {<<: *policy, shaping: 20.0}}
  - {name: pol-priv-noise5-shape, kind: train-policy, inputs: {model: none},
     config: {<<: *policy, hole_noise_mm: 5.0, shaping: 100.0}}
  - {name: eval-hole-shape-range0, kind: eval, inputs: {policy: pol-hole-shape-range0}, config: *eval,
     runtime: *workers}
  - {name: eval-hole-shape-s0, kind: eval, inputs: {policy: pol-hole-shape-s0}, config: *eval, runtime: *workers}
  - {name: eval-priv-noise5-shape, kind: eval, inputs: {policy: pol-priv-noise5-shape}, config: *eval,
     runtime: *workers}

  # --- less exploration noise: log std -1.5 (2.2 mm a step) instead of -0.5 (6 mm): near the box a 6 mm draw
  # lands the peg on the box top, and the fixed-box policy on z learns to hold 50 mm above the hole (it rises
  # back there when placed 10 or 30 mm above it)
  - {name: pol-hole-lowstd-range0, kind: train-policy, inputs: {model: repr-hole},
     config: {<<: *policy, log_std_init: -1.5, box_range_mm: 0}}
  - {name: pol-hole-lowstd-s0, kind: train-policy, inputs: {model: repr-hole}, config: {<<: *policy, log_std_init: -1.5}}
  - {name: eval-hole-lowstd-range0, kind: eval, inputs: {policy: pol-hole-lowstd-range0}, config: *eval,
     runtime: *workers}
  - {name: eval-hole-lowstd-s0, kind: eval, inputs: {policy: pol-hole-lowstd-s0}, config: *eval, runtime: *workers}

  # --- the privileged policy with strong shaping (100 per metre towards the hole's bottom): seed 2 of the plain
  # privileged policy holds aligned 50 mm above the hole for the whole episode (0/50), seeds 0 and 1 complete
  - {name: pol-priv-shape-s0, kind: train-policy, inputs: {model: none}, config: {<<: *policy, shaping: 100.0}}
  - {name: pol-priv-shape-s1, kind: train-policy, inputs: {model: none}, config: {<<: *policy, seed: 1, shaping: 100.0}}
  - {name: pol-priv-shape-s2, kind: train-policy, inputs: {model: none}, config: {<<: *policy, seed: 2, shaping: 100.0}}
  - {name: eval-priv-shape-s0, kind: eval, inputs: {policy: pol-priv-shape-s0}, config: *eval, runtime: *workers}
  - {name: eval-priv-shape-s1, kind: eval, inputs: {policy: pol-priv-shape-s1}, config: *eval, runtime: *workers}
  - {name: eval-priv-shape-s2, kind: eval, inputs: {policy: pol-priv-shape-s2}, config: *eval, runtime: *workers}
  # the same shaping for policies on z (seed 2 of the privileged one goes from 0/50 to 43/50 with it)
  - {name: pol-hole-shape100-s0, kind: train-policy, inputs: {model: repr-hole}, config: {<<: *policy, shaping: 100.0}}
  - {name: eval-hole-shape100-s0, kind: eval, inputs: {policy: pol-hole-shape100-s0}, config: *eval,
     runtime: *workers}
  # the encoder's own hole estimate (its hole head on z) beside z: the privileged state's form, from the robot's data
  - {name: pol-hole-est-shape100-s0, kind: train-policy, inputs: {model: repr-hole},
     config: {<<: *policy, shaping: 100.0, with_hole_estimate: true}}
  - {name: eval-hole-est-shape100-s0, kind: eval, inputs: {policy: pol-hole-est-shape100-s0}, config: *eval,
     runtime: *workers}

  # --- how large an error in the hole's position touch can make up for (privileged state + per-episode noise)
  - {name: pol-priv-noise2, kind: train-policy, inputs: {model: none}, config: {<<: *policy, hole_noise_mm: 2.0}}
  - {name: pol-priv-noise5, kind: train-policy, inputs: {model: none}, config: {<<: *policy, hole_noise_mm: 5.0}}
  - {name: pol-priv-noise10, kind: train-policy, inputs: {model: none}, config: {<<: *policy, hole_noise_mm: 10.0}}
  - {name: eval-priv-noise2, kind: eval, inputs: {policy: pol-priv-noise2}, config: *eval, runtime: *workers}
  - {name: eval-priv-noise5, kind: eval, inputs: {policy: pol-priv-noise5}, config: *eval, runtime: *workers}
  - {name: eval-priv-noise10, kind: eval, inputs: {policy: pol-priv-noise10}, config: *eval, runtime: *workers}

  # --- how far vision carries: completion against the box's placement range (fixed, +-20 mm, +-50 mm; the
  # default 120 x 240 mm is the rows above)
  - {name: pol-priv-range0, kind: train-policy, inputs: {model: none}, config: {<<: *policy, box_range_mm: 0}}
  - {name: pol-priv-range20, kind: train-policy, inputs: {model: none}, config: {<<: *policy, box_range_mm: 20}}
  - {name: pol-priv-range50, kind: train-policy, inputs: {model: none}, config: {<<: *policy, box_range_mm: 50}}
  - {name: pol-hole-range0, kind: train-policy, inputs: {model: repr-hole}, config: {<<: *policy, box_range_mm: 0}}
  - {name: pol-hole-range20, kind: train-policy, inputs: {model: repr-hole}, config: {<<: *policy, box_range_mm: 20}}
  - {name: pol-hole-range50, kind: train-policy, inputs: {model: repr-hole}, config: {<<: *policy, box_range_mm: 50}}
  - {name: eval-priv-range0, kind: eval, inputs: {policy: pol-priv-range0}, config: *eval, runtime: *workers}
  - {name: eval-priv-range20, kind: eval, inputs: {policy: pol-priv-range20}, config: *eval, runtime: *workers}
  - {name: eval-priv-range50, kind: eval, inputs: {policy: pol-priv-range50}, config: *eval, runtime: *workers}
  - {name: eval-hole-range0, kind: eval, inputs: {policy: pol-hole-range0}, config: *eval, runtime: *workers}
  - {name: eval-hole-range20, kind: eval, inputs: {policy: pol-hole-range20}, config: *eval, runtime: *workers}
  - {name: eval-hole-range50, kind: eval, inputs: {policy: pol-hole-range50}, config: *eval, runtime: *workers}

  # --- on-policy data, round 1 (DAgger-style). On the states the shaped policy on z visits, repr-hole's hole head
  # is 56.5 mm off (11.6 on the probe's random and heuristic states): z is read off states its data lack. That
  # policy now drives explore's first 20-150 steps of 400 new placements (episodes 400-799 of seed 0), the
  # heuristic then inserts, so the hindsight hole target labels the policy's states; the episodes join the first
  # 400, relabelled alike, and repr-hole is trained again on the whole (one change: the data). The leading
  # indicator is the hole head's error on that policy's states (probe-*-onpolicy), before any RL.
  - name: collect-dagger1
    kind: collect
    inputs: {policy: pol-hole-shape100-s0}
    config: {policy: explore, pegs: [square], episodes: 400, seed: 0, first_episode: 400, max_steps: 200,
             settle_steps: 5, image_size: 64, explore_steps: [20, 150]}
    runtime: {workers: 2}
  # the first 400 again, in the current layout (the stage above wrote depth as a video and recorded an episode's
  # outcome before each step: datasets of two layouts do not merge); the same config, seeds and episodes
  - {name: collect-v2, kind: collect, config: *collect, runtime: {workers: 2}}
  - name: merge-dagger1
    kind: merge
    inputs: {dataset: collect-v2, add: collect-dagger1}
    config: {alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}}
  - {name: push-dagger1, kind: push, inputs: {dataset: merge-dagger1}}
  # 4 epochs of twice the frames: the same number of gradient steps as repr-hole's 8, so the data is the change
  - name: repr-hole-dagger1
    kind: train-repr
    inputs: {dataset: push-dagger1}
    config:
      <<: *repr
      epochs: 4
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0}
  - {name: probe-hole-onpolicy, kind: probe, inputs: {model: repr-hole, policy: pol-hole-shape100-s0},
     config: &probe_on {episodes: 40, steps: 200, seed: 99}}
  - {name: probe-hole-dagger1-onpolicy, kind: probe, inputs: {model: repr-hole-dagger1, policy: pol-hole-shape100-s0},
     config: *probe_on}
  - {name: probe-hole-dagger1, kind: probe, inputs: {model: repr-hole-dagger1}, config: *probe}
  - {name: pol-hole-dagger1-shape100-s0, kind: train-policy, inputs: {model: repr-hole-dagger1},
     config: {<<: *policy, shaping: 100.0}}
  - {name: eval-hole-dagger1-shape100-s0, kind: eval, inputs: {policy: pol-hole-dagger1-shape100-s0}, config: *eval,
     runtime: *workers}

  # --- the hole estimate remembered over the episode (--hole-memory): on the states the policy with the estimate
  # visits (pressing on the box top, the arm over the box) the per-frame estimate is worst; a world-frame mean
  # over the frames without F/T contact keeps what the clear views said. One change from pol-hole-est-shape100-s0.
  - {name: probe-hole-est-onpolicy, kind: probe, inputs: {model: repr-hole, policy: pol-hole-est-shape100-s0},
     config: *probe_on}
  - {name: pol-hole-mem-shape100-s0, kind: train-policy, inputs: {model: repr-hole},
     config: {<<: *policy, shaping: 100.0, with_hole_estimate: true, hole_memory: true}}
  - {name: eval-hole-mem-shape100-s0, kind: eval, inputs: {policy: pol-hole-mem-shape100-s0}, config: *eval,
     runtime: *workers}
  - {name: probe-hole-mem-onpolicy, kind: probe, inputs: {model: repr-hole, policy: pol-hole-mem-shape100-s0},
     config: *probe_on}

  # --- the hole head in the world frame (model.hole_frame: world): the camera is fixed, so the images say where the
  # box is; the head predicts that, and the tip's own position (proprioception) is subtracted. A supervised locator
  # from the same reset frames: 5.0 mm in the world frame against 12.1 mm for the offset from the tip with the tip
  # given (results/insertion/vision_precision.py). The first 400 placements in the current layout (collect-v2:
  # depth as an array; the first dataset's depth video is refused for training), labelled alike; repr-hole-v2 is
  # repr-hole on them (the control), repr-hole-world the one change.
  - {name: label-v2, kind: label, inputs: {dataset: collect-v2},
     config: {alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}}}
  - {name: push-v2, kind: push, inputs: {dataset: label-v2}}
  - name: repr-hole-v2
    kind: train-repr
    inputs: {dataset: push-v2}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0}
  - {name: probe-hole-v2, kind: probe, inputs: {model: repr-hole-v2}, config: *probe}
  - name: repr-hole-world
    kind: train-repr
    inputs: {dataset: push-v2}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0,
              hole_frame: world}
  - {name: probe-hole-world, kind: probe, inputs: {model: repr-hole-world}, config: *probe}
  - {name: probe-hole-world-est-onpolicy, kind: probe, inputs: {model: repr-hole-world, policy: pol-hole-est-shape100-s0},
     config: *probe_on}
  - {name: pol-hole-world-mem-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world},
     config: {<<: *policy, shaping: 100.0, with_hole_estimate: true, hole_memory: true}}
  - {name: eval-hole-world-mem-shape100-s0, kind: eval, inputs: {policy: pol-hole-world-mem-shape100-s0}, config: *eval,
     runtime: *workers}
  # the control for that policy: the tip-frame head on the same data (one change: the frame), the same policy
  - {name: pol-hole-v2-mem-shape100-s0, kind: train-policy, inputs: {model: repr-hole-v2},
     config: {<<: *policy, shaping: 100.0, with_hole_estimate: true, hole_memory: true}}
  - {name: eval-hole-v2-mem-shape100-s0, kind: eval, inputs: {policy: pol-hole-v2-mem-shape100-s0}, config: *eval,
     runtime: *workers}

  # --- how much the exploration noise completes: the policies on z complete 12-37 % of their training episodes
  # (stochastic actions) and 2-10 % deterministically; the same 50 placements with actions drawn (--stochastic)
  - {name: eval-hole-est-shape100-s0-stochastic, kind: eval, inputs: {policy: pol-hole-est-shape100-s0},
     config: {<<: *eval, stochastic: true}, runtime: *workers}
  - {name: eval-hole-mem-shape100-s0-stochastic, kind: eval, inputs: {policy: pol-hole-mem-shape100-s0},
     config: {<<: *eval, stochastic: true}, runtime: *workers}
  - {name: eval-hole-world-mem-shape100-s0-stochastic, kind: eval, inputs: {policy: pol-hole-world-mem-shape100-s0},
     config: {<<: *eval, stochastic: true}, runtime: *workers}
  - {name: eval-priv-shape-s0-stochastic, kind: eval, inputs: {policy: pol-priv-shape-s0},
     config: {<<: *eval, stochastic: true}, runtime: *workers}

  # --- more placements: a supervised locator from one reset frame (results/insertion/vision_precision.py) finds the
  # hole to 7.9 mm from 400 placements and 5.0 mm from 1,000 at 64 px, so the data's 400 placements bound the head.
  # 800 new placements (episodes 1200-1999 of seed 0: no other collection uses them; shorter random phases), merged
  # with the first 400; 3 epochs, about repr-hole's gradient steps.
  - name: collect-many
    kind: collect
    config: {policy: explore, pegs: [square], episodes: 800, seed: 0, first_episode: 1200, max_steps: 200,
             settle_steps: 5, image_size: 64, explore_steps: [0, 30]}
    runtime: {workers: 2}
  - name: merge-many
    kind: merge
    inputs: {dataset: collect-v2, add: collect-many}
    config: {alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}}
  - {name: push-many, kind: push, inputs: {dataset: merge-many}}
  - name: repr-hole-many
    kind: train-repr
    inputs: {dataset: push-many}
    config:
      <<: *repr
      epochs: 3
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0}
  - {name: probe-hole-many, kind: probe, inputs: {model: repr-hole-many}, config: *probe}
  - {name: probe-hole-many-est-onpolicy, kind: probe, inputs: {model: repr-hole-many, policy: pol-hole-est-shape100-s0},
     config: *probe_on}
  - {name: pol-hole-many-mem-shape100-s0, kind: train-policy, inputs: {model: repr-hole-many},
     config: {<<: *policy, shaping: 100.0, with_hole_estimate: true, hole_memory: true}}
  - {name: eval-hole-many-mem-shape100-s0, kind: eval, inputs: {policy: pol-hole-many-mem-shape100-s0}, config: *eval,
     runtime: *workers}

  # --- 128 px, many placements, the world-frame head (results/insertion: three seeds run): the
  # diagnostic's 2.5 mm at 128 px from 1,000 placements is below the 5 mm where the privileged policy's search
  # still completes 52-76 %. 1,200 new placements (episodes 2000-3199 of seed 0, used by no other stage),
  # 3 epochs; policies with the remembered estimate over three seeds.
  - name: collect-128
    kind: collect
    config: {policy: explore, pegs: [square], episodes: 1200, seed: 0, first_episode: 2000, max_steps: 200,
             settle_steps: 5, image_size: 128, explore_steps: [0, 30]}
    runtime: {workers: 2}
  - {name: label-128, kind: label, inputs: {dataset: collect-128},
     config: {alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}}}
  - {name: push-128, kind: push, inputs: {dataset: label-128}}
  - name: repr-hole-world-128
    kind: train-repr
    inputs: {dataset: push-128}
    config:
      <<: *repr
      epochs: 3
      model: {image_size: 128, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0,
              hole_frame: world}
  - {name: probe-hole-world-128, kind: probe, inputs: {model: repr-hole-world-128}, config: *probe}
  - {name: pol-hole-world-128-mem-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: &policy128 {<<: *policy, image_size: 128, shaping: 100.0, with_hole_estimate: true, hole_memory: true}}
  - {name: pol-hole-world-128-mem-shape100-s1, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, seed: 1}}
  - {name: pol-hole-world-128-mem-shape100-s2, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, seed: 2}}
  - {name: eval-hole-world-128-mem-shape100-s0, kind: eval, inputs: {policy: pol-hole-world-128-mem-shape100-s0},
     config: *eval, runtime: *workers}
  - {name: eval-hole-world-128-mem-shape100-s1, kind: eval, inputs: {policy: pol-hole-world-128-mem-shape100-s1},
     config: *eval, runtime: *workers}
  - {name: eval-hole-world-128-mem-shape100-s2, kind: eval, inputs: {policy: pol-hole-world-128-mem-shape100-s2},
     config: *eval, runtime: *workers}

  # --- next (not run yet): what z itself gives the 128 px policy: the raw proprioception beside z and the
  # estimate, then the same without z (the policy sees the robot's own kinematics and the remembered estimate)
  - {name: pol-hole-world-128-mem-prop-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true}}
  - {name: eval-hole-world-128-mem-prop-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-prop-shape100-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-noz-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, without_z: true}}
  - {name: eval-hole-world-128-mem-noz-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-noz-shape100-s0}, config: *eval, runtime: *workers}
  # the F/T window's mean beside them (--with-ft: the privileged state's force_torque_mean part, from the robot's
  # own wrist sensor): the privileged state with a 5 mm hole error completes 76 % and has the forces its search
  # acts on as 6 numbers; these policies have them only inside z. One change from the -prop- and -noz- rows.
  - {name: pol-hole-world-128-mem-noz-ft-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, without_z: true}}
  - {name: eval-hole-world-128-mem-noz-ft-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-noz-ft-shape100-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-prop-ft-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true}}
  - {name: eval-hole-world-128-mem-prop-ft-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-prop-ft-shape100-s0}, config: *eval, runtime: *workers}
  # their seeds 1 and 2 (the spread over three seeds the acceptance asks for)
  - {name: pol-hole-world-128-mem-prop-ft-shape100-s1, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, seed: 1}}
  - {name: pol-hole-world-128-mem-prop-ft-shape100-s2, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, seed: 2}}
  - {name: eval-hole-world-128-mem-prop-ft-shape100-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-prop-ft-shape100-s1}, config: *eval, runtime: *workers}
  - {name: eval-hole-world-128-mem-prop-ft-shape100-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-prop-ft-shape100-s2}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-noz-ft-shape100-s1, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, without_z: true, seed: 1}}
  - {name: pol-hole-world-128-mem-noz-ft-shape100-s2, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, without_z: true, seed: 2}}
  - {name: eval-hole-world-128-mem-noz-ft-shape100-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-noz-ft-shape100-s1}, config: *eval, runtime: *workers}
  - {name: eval-hole-world-128-mem-noz-ft-shape100-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-noz-ft-shape100-s2}, config: *eval, runtime: *workers}
  # z as its 8 leading principal components (--z-components 8, fitted on the random-action frames that
  # standardize the features) beside the same parts: is it z's 128 inputs that cost the -prop-ft- policy half of
  # what the -noz-ft- one completes, or what z says? One change from the -prop-ft- rows.
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-s1, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 1}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-s1}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-s2, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 2}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-s2}, config: *eval, runtime: *workers}
  # the RL budget, one change from the pc8 rows: 2,000 training episodes instead of 1,000, trained on from each
  # seed's 1,000-episode checkpoint (inputs.start; a clean run trains the first 1,000 episodes as those stages do).
  # Seed 1 of the F/T policies learns the search late (its completion still climbing at 1,000 episodes).
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s1, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-shape100-s1},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 1, episodes: 2000}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e2000-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s1}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s0, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-shape100-s0},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, episodes: 2000}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e2000-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s2, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-shape100-s2},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 2, episodes: 2000}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e2000-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s2}, config: *eval, runtime: *workers}
  # the deterministic policy's fixed point: pressing beside the hole, a memoryless policy sees the same observation
  # each step and sends the same action. One change from the pc8 rows: the policy also sees how long it has
  # pressed (--contact-steps, the frames in a row in F/T contact, in seconds), at 1,000 and 2,000 episodes.
  - {name: pol-hole-world-128-mem-pc8-ft-cs-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, contact_steps: true}}
  - {name: eval-hole-world-128-mem-pc8-ft-cs-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cs-shape100-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s0, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-cs-shape100-s0},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, contact_steps: true, episodes: 2000}}
  - {name: eval-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-cs-shape100-s1, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, contact_steps: true, seed: 1}}
  - {name: eval-hole-world-128-mem-pc8-ft-cs-shape100-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cs-shape100-s1}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s1, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-cs-shape100-s1},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, contact_steps: true, seed: 1, episodes: 2000}}
  - {name: eval-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s1}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-cs-shape100-s2, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, contact_steps: true, seed: 2}}
  - {name: eval-hole-world-128-mem-pc8-ft-cs-shape100-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cs-shape100-s2}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s2, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-cs-shape100-s2},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, contact_steps: true, seed: 2, episodes: 2000}}
  - {name: eval-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s2}, config: *eval, runtime: *workers}
  # seed 1 at 1,000 episodes, with and without the count, its actions drawn
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-s1-stochastic, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-s1}, config: {<<: *eval, stochastic: true},
     runtime: *workers}
  - {name: eval-hole-world-128-mem-pc8-ft-cs-shape100-s1-stochastic, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cs-shape100-s1}, config: {<<: *eval, stochastic: true},
     runtime: *workers}
  # seed 1's gap between its drawn and its deterministic actions (35 against 14 / 50 without the count)
  - {name: eval-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s1-stochastic, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cs-shape100-e2000-s1}, config: {<<: *eval, stochastic: true},
     runtime: *workers}
  # the count bounded to unit scale, one change from the -cs- rows: 1 - exp(-seconds) (--contact-steps bounded, in
  # [0, 1)) instead of seconds up to 10, beside standardized inputs; with the count in seconds two seeds of three
  # learned early to stay off the box
  - {name: pol-hole-world-128-mem-pc8-ft-cb-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, contact_steps: true, contact_form: bounded}}
  - {name: eval-hole-world-128-mem-pc8-ft-cb-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cb-shape100-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-cb-shape100-s1, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, contact_steps: true, contact_form: bounded, seed: 1}}
  - {name: eval-hole-world-128-mem-pc8-ft-cb-shape100-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cb-shape100-s1}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-cb-shape100-s2, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, contact_steps: true, contact_form: bounded, seed: 2}}
  - {name: eval-hole-world-128-mem-pc8-ft-cb-shape100-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-cb-shape100-s2}, config: *eval, runtime: *workers}
  # seed 2 at 2,000 episodes, its actions drawn (seed 1: 23 / 50 deterministic, 34 / 50 drawn)
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e2000-s2-stochastic, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s2}, config: {<<: *eval, stochastic: true},
     runtime: *workers}
  # the budget, one change: the control trained on to 3,000 episodes (2,000: 13, 23, 30 / 50)
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-e3000-s0, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s0},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, episodes: 3000}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e3000-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e3000-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-e3000-s1, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s1},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 1, episodes: 3000}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e3000-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e3000-s1}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-e3000-s2, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s2},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 2, episodes: 3000}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e3000-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e3000-s2}, config: *eval, runtime: *workers}
  # the budget, one change: the control trained on to 4,000 episodes (3,000: 22, 44, 42 / 50)
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s0, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-shape100-e3000-s0},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, episodes: 4000}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s1, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-shape100-e3000-s1},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 1, episodes: 4000}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s1}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s2, kind: train-policy,
     inputs: {model: repr-hole-world-128, start: pol-hole-world-128-mem-pc8-ft-shape100-e3000-s2},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 2, episodes: 4000}}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s2}, config: *eval, runtime: *workers}
  # --- how far vision carries (item 5): the best policies on z (4,000 episodes) and the privileged policies with
  # the same shaping, each trained on the default placements, evaluated on the same 50 episodes' seed with the box
  # fixed at the centre of its range, within +-20 mm and +-50 mm (vt compare: placement_range.png)
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s0-range0, kind: eval, inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s0},
     config: {<<: *eval, box_range_mm: 0}, runtime: *workers}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s0-range20, kind: eval, inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s0},
     config: {<<: *eval, box_range_mm: 20}, runtime: *workers}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s0-range50, kind: eval, inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s0},
     config: {<<: *eval, box_range_mm: 50}, runtime: *workers}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s1-range0, kind: eval, inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s1},
     config: {<<: *eval, box_range_mm: 0}, runtime: *workers}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s1-range20, kind: eval, inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s1},
     config: {<<: *eval, box_range_mm: 20}, runtime: *workers}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s1-range50, kind: eval, inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s1},
     config: {<<: *eval, box_range_mm: 50}, runtime: *workers}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s2-range0, kind: eval, inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s2},
     config: {<<: *eval, box_range_mm: 0}, runtime: *workers}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s2-range20, kind: eval, inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s2},
     config: {<<: *eval, box_range_mm: 20}, runtime: *workers}
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e4000-s2-range50, kind: eval, inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e4000-s2},
     config: {<<: *eval, box_range_mm: 50}, runtime: *workers}
  - {name: eval-priv-shape-s0-range0, kind: eval, inputs: {policy: pol-priv-shape-s0},
     config: {<<: *eval, box_range_mm: 0}, runtime: *workers}
  - {name: eval-priv-shape-s0-range20, kind: eval, inputs: {policy: pol-priv-shape-s0},
     config: {<<: *eval, box_range_mm: 20}, runtime: *workers}
  - {name: eval-priv-shape-s0-range50, kind: eval, inputs: {policy: pol-priv-shape-s0},
     config: {<<: *eval, box_range_mm: 50}, runtime: *workers}
  - {name: eval-priv-shape-s1-range0, kind: eval, inputs: {policy: pol-priv-shape-s1},
     config: {<<: *eval, box_range_mm: 0}, runtime: *workers}
  - {name: eval-priv-shape-s1-range20, kind: eval, inputs: {policy: pol-priv-shape-s1},
     config: {<<: *eval, box_range_mm: 20}, runtime: *workers}
  - {name: eval-priv-shape-s1-range50, kind: eval, inputs: {policy: pol-priv-shape-s1},
     config: {<<: *eval, box_range_mm: 50}, runtime: *workers}
  - {name: eval-priv-shape-s2-range0, kind: eval, inputs: {policy: pol-priv-shape-s2},
     config: {<<: *eval, box_range_mm: 0}, runtime: *workers}
  - {name: eval-priv-shape-s2-range20, kind: eval, inputs: {policy: pol-priv-shape-s2},
     config: {<<: *eval, box_range_mm: 20}, runtime: *workers}
  - {name: eval-priv-shape-s2-range50, kind: eval, inputs: {policy: pol-priv-shape-s2},
     config: {<<: *eval, box_range_mm: 50}, runtime: *workers}
  # --- the paper's ordering at 128 px (item 2): one representation per modality group, each with the same data,
  # epochs and world-frame hole head as repr-hole-world-128 (all modalities); each policy sees what its group
  # gives it beside the robot's own kinematics (the hole estimate is in the world frame): vision only, no F/T;
  # haptics only, the F/T mean. The same budget as the all-modality `-pc8-ft-` rows (1,000 episodes).
  - name: repr-vision-world-128
    kind: train-repr
    inputs: {dataset: push-128}
    config:
      <<: *repr
      epochs: 3
      model: {image_size: 128, z_dim: 128, fusion: concat, modalities: [rgb, depth], hole_weight: 1.0, hole_frame: world}
  - name: repr-haptic-world-128
    kind: train-repr
    inputs: {dataset: push-128}
    config:
      <<: *repr
      epochs: 3
      model: {image_size: 128, z_dim: 128, fusion: concat, modalities: [ft, proprio], hole_weight: 1.0, hole_frame: world}
  - {name: probe-vision-world-128, kind: probe, inputs: {model: repr-vision-world-128}, config: *probe}
  - {name: probe-haptic-world-128, kind: probe, inputs: {model: repr-haptic-world-128}, config: *probe}
  - {name: pol-vision-world-128-mem-pc8-shape100-s0, kind: train-policy, inputs: {model: repr-vision-world-128},
     config: {<<: *policy128, with_proprio: true, z_components: 8}}
  - {name: pol-vision-world-128-mem-pc8-shape100-s1, kind: train-policy, inputs: {model: repr-vision-world-128},
     config: {<<: *policy128, with_proprio: true, z_components: 8, seed: 1}}
  - {name: pol-vision-world-128-mem-pc8-shape100-s2, kind: train-policy, inputs: {model: repr-vision-world-128},
     config: {<<: *policy128, with_proprio: true, z_components: 8, seed: 2}}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-s0, kind: train-policy, inputs: {model: repr-haptic-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8}}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-s1, kind: train-policy, inputs: {model: repr-haptic-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 1}}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-s2, kind: train-policy, inputs: {model: repr-haptic-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 2}}
  - {name: eval-vision-world-128-mem-pc8-shape100-s0, kind: eval, inputs: {policy: pol-vision-world-128-mem-pc8-shape100-s0}, config: *eval,
     runtime: *workers}
  - {name: eval-vision-world-128-mem-pc8-shape100-s1, kind: eval, inputs: {policy: pol-vision-world-128-mem-pc8-shape100-s1}, config: *eval,
     runtime: *workers}
  - {name: eval-vision-world-128-mem-pc8-shape100-s2, kind: eval, inputs: {policy: pol-vision-world-128-mem-pc8-shape100-s2}, config: *eval,
     runtime: *workers}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-s0, kind: eval, inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-s0}, config: *eval,
     runtime: *workers}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-s1, kind: eval, inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-s1}, config: *eval,
     runtime: *workers}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-s2, kind: eval, inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-s2}, config: *eval,
     runtime: *workers}
  # the ordering at the budget where all modalities pass the bar, one change from the 1,000-episode rows: each
  # modality group's policies trained on, 1,000 episodes at a time, as the all-modality -e2000- ... -e4000- rows were
  - {name: pol-vision-world-128-mem-pc8-shape100-e2000-s0, kind: train-policy,
     inputs: {model: repr-vision-world-128, start: pol-vision-world-128-mem-pc8-shape100-s0},
     config: {<<: *policy128, with_proprio: true, z_components: 8, episodes: 2000}}
  - {name: eval-vision-world-128-mem-pc8-shape100-e2000-s0, kind: eval,
     inputs: {policy: pol-vision-world-128-mem-pc8-shape100-e2000-s0}, config: *eval, runtime: *workers}
  - {name: pol-vision-world-128-mem-pc8-shape100-e2000-s1, kind: train-policy,
     inputs: {model: repr-vision-world-128, start: pol-vision-world-128-mem-pc8-shape100-s1},
     config: {<<: *policy128, with_proprio: true, z_components: 8, seed: 1, episodes: 2000}}
  - {name: eval-vision-world-128-mem-pc8-shape100-e2000-s1, kind: eval,
     inputs: {policy: pol-vision-world-128-mem-pc8-shape100-e2000-s1}, config: *eval, runtime: *workers}
  - {name: pol-vision-world-128-mem-pc8-shape100-e2000-s2, kind: train-policy,
     inputs: {model: repr-vision-world-128, start: pol-vision-world-128-mem-pc8-shape100-s2},
     config: {<<: *policy128, with_proprio: true, z_components: 8, seed: 2, episodes: 2000}}
  - {name: eval-vision-world-128-mem-pc8-shape100-e2000-s2, kind: eval,
     inputs: {policy: pol-vision-world-128-mem-pc8-shape100-e2000-s2}, config: *eval, runtime: *workers}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-e2000-s0, kind: train-policy,
     inputs: {model: repr-haptic-world-128, start: pol-haptic-world-128-mem-pc8-ft-shape100-s0},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, episodes: 2000}}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-e2000-s0, kind: eval,
     inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-e2000-s0}, config: *eval, runtime: *workers}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-e2000-s1, kind: train-policy,
     inputs: {model: repr-haptic-world-128, start: pol-haptic-world-128-mem-pc8-ft-shape100-s1},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 1, episodes: 2000}}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-e2000-s1, kind: eval,
     inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-e2000-s1}, config: *eval, runtime: *workers}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-e2000-s2, kind: train-policy,
     inputs: {model: repr-haptic-world-128, start: pol-haptic-world-128-mem-pc8-ft-shape100-s2},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 2, episodes: 2000}}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-e2000-s2, kind: eval,
     inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-e2000-s2}, config: *eval, runtime: *workers}
  - {name: pol-vision-world-128-mem-pc8-shape100-e3000-s0, kind: train-policy,
     inputs: {model: repr-vision-world-128, start: pol-vision-world-128-mem-pc8-shape100-e2000-s0},
     config: {<<: *policy128, with_proprio: true, z_components: 8, episodes: 3000}}
  - {name: eval-vision-world-128-mem-pc8-shape100-e3000-s0, kind: eval,
     inputs: {policy: pol-vision-world-128-mem-pc8-shape100-e3000-s0}, config: *eval, runtime: *workers}
  - {name: pol-vision-world-128-mem-pc8-shape100-e3000-s1, kind: train-policy,
     inputs: {model: repr-vision-world-128, start: pol-vision-world-128-mem-pc8-shape100-e2000-s1},
     config: {<<: *policy128, with_proprio: true, z_components: 8, seed: 1, episodes: 3000}}
  - {name: eval-vision-world-128-mem-pc8-shape100-e3000-s1, kind: eval,
     inputs: {policy: pol-vision-world-128-mem-pc8-shape100-e3000-s1}, config: *eval, runtime: *workers}
  - {name: pol-vision-world-128-mem-pc8-shape100-e3000-s2, kind: train-policy,
     inputs: {model: repr-vision-world-128, start: pol-vision-world-128-mem-pc8-shape100-e2000-s2},
     config: {<<: *policy128, with_proprio: true, z_components: 8, seed: 2, episodes: 3000}}
  - {name: eval-vision-world-128-mem-pc8-shape100-e3000-s2, kind: eval,
     inputs: {policy: pol-vision-world-128-mem-pc8-shape100-e3000-s2}, config: *eval, runtime: *workers}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-e3000-s0, kind: train-policy,
     inputs: {model: repr-haptic-world-128, start: pol-haptic-world-128-mem-pc8-ft-shape100-e2000-s0},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, episodes: 3000}}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-e3000-s0, kind: eval,
     inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-e3000-s0}, config: *eval, runtime: *workers}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-e3000-s1, kind: train-policy,
     inputs: {model: repr-haptic-world-128, start: pol-haptic-world-128-mem-pc8-ft-shape100-e2000-s1},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 1, episodes: 3000}}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-e3000-s1, kind: eval,
     inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-e3000-s1}, config: *eval, runtime: *workers}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-e3000-s2, kind: train-policy,
     inputs: {model: repr-haptic-world-128, start: pol-haptic-world-128-mem-pc8-ft-shape100-e2000-s2},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 2, episodes: 3000}}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-e3000-s2, kind: eval,
     inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-e3000-s2}, config: *eval, runtime: *workers}
  - {name: pol-vision-world-128-mem-pc8-shape100-e4000-s0, kind: train-policy,
     inputs: {model: repr-vision-world-128, start: pol-vision-world-128-mem-pc8-shape100-e3000-s0},
     config: {<<: *policy128, with_proprio: true, z_components: 8, episodes: 4000}}
  - {name: eval-vision-world-128-mem-pc8-shape100-e4000-s0, kind: eval,
     inputs: {policy: pol-vision-world-128-mem-pc8-shape100-e4000-s0}, config: *eval, runtime: *workers}
  - {name: pol-vision-world-128-mem-pc8-shape100-e4000-s1, kind: train-policy,
     inputs: {model: repr-vision-world-128, start: pol-vision-world-128-mem-pc8-shape100-e3000-s1},
     config: {<<: *policy128, with_proprio: true, z_components: 8, seed: 1, episodes: 4000}}
  - {name: eval-vision-world-128-mem-pc8-shape100-e4000-s1, kind: eval,
     inputs: {policy: pol-vision-world-128-mem-pc8-shape100-e4000-s1}, config: *eval, runtime: *workers}
  - {name: pol-vision-world-128-mem-pc8-shape100-e4000-s2, kind: train-policy,
     inputs: {model: repr-vision-world-128, start: pol-vision-world-128-mem-pc8-shape100-e3000-s2},
     config: {<<: *policy128, with_proprio: true, z_components: 8, seed: 2, episodes: 4000}}
  - {name: eval-vision-world-128-mem-pc8-shape100-e4000-s2, kind: eval,
     inputs: {policy: pol-vision-world-128-mem-pc8-shape100-e4000-s2}, config: *eval, runtime: *workers}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-e4000-s0, kind: train-policy,
     inputs: {model: repr-haptic-world-128, start: pol-haptic-world-128-mem-pc8-ft-shape100-e3000-s0},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, episodes: 4000}}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-e4000-s0, kind: eval,
     inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-e4000-s0}, config: *eval, runtime: *workers}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-e4000-s1, kind: train-policy,
     inputs: {model: repr-haptic-world-128, start: pol-haptic-world-128-mem-pc8-ft-shape100-e3000-s1},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 1, episodes: 4000}}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-e4000-s1, kind: eval,
     inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-e4000-s1}, config: *eval, runtime: *workers}
  - {name: pol-haptic-world-128-mem-pc8-ft-shape100-e4000-s2, kind: train-policy,
     inputs: {model: repr-haptic-world-128, start: pol-haptic-world-128-mem-pc8-ft-shape100-e3000-s2},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, seed: 2, episodes: 4000}}
  - {name: eval-haptic-world-128-mem-pc8-ft-shape100-e4000-s2, kind: eval,
     inputs: {policy: pol-haptic-world-128-mem-pc8-ft-shape100-e4000-s2}, config: *eval, runtime: *workers}
  # the baseline row at 128 px (item 3): the paper's model and objectives unchanged (no hole head) on the same data
  # and epochs as repr-hole-world-128; its policies see z's 8 components, the proprioception and the F/T mean (no
  # hole estimate: the paper's model has none), the -pc8-ft- rows' budget
  - name: repr-paper-128
    kind: train-repr
    inputs: {dataset: push-128}
    config:
      <<: *repr
      epochs: 3
      model: {image_size: 128, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio]}
  - {name: probe-paper-128, kind: probe, inputs: {model: repr-paper-128}, config: *probe}
  - {name: pol-paper-128-pc8-ft-shape100-s0, kind: train-policy, inputs: {model: repr-paper-128},
     config: {<<: *policy128, with_hole_estimate: false, hole_memory: false, with_proprio: true, with_ft: true,
              z_components: 8}}
  - {name: eval-paper-128-pc8-ft-shape100-s0, kind: eval, inputs: {policy: pol-paper-128-pc8-ft-shape100-s0},
     config: *eval, runtime: *workers}
  - {name: pol-paper-128-pc8-ft-shape100-s1, kind: train-policy, inputs: {model: repr-paper-128},
     config: {<<: *policy128, with_hole_estimate: false, hole_memory: false, with_proprio: true, with_ft: true,
              z_components: 8, seed: 1}}
  - {name: eval-paper-128-pc8-ft-shape100-s1, kind: eval, inputs: {policy: pol-paper-128-pc8-ft-shape100-s1},
     config: *eval, runtime: *workers}
  - {name: pol-paper-128-pc8-ft-shape100-s2, kind: train-policy, inputs: {model: repr-paper-128},
     config: {<<: *policy128, with_hole_estimate: false, hole_memory: false, with_proprio: true, with_ft: true,
              z_components: 8, seed: 2}}
  - {name: eval-paper-128-pc8-ft-shape100-s2, kind: eval, inputs: {policy: pol-paper-128-pc8-ft-shape100-s2},
     config: *eval, runtime: *workers}
  # the hole head's share through z alone, one change from the all-modality -pc8-ft- rows (and from the paper-model
  # rows above by the encoder only): the policy sees z's 8 components, the proprioception and the F/T mean of
  # repr-hole-world-128, without the head's estimate
  - {name: pol-hole-world-128-noest-pc8-ft-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_hole_estimate: false, hole_memory: false, with_proprio: true, with_ft: true,
              z_components: 8}}
  - {name: eval-hole-world-128-noest-pc8-ft-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-noest-pc8-ft-shape100-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-noest-pc8-ft-shape100-s1, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_hole_estimate: false, hole_memory: false, with_proprio: true, with_ft: true,
              z_components: 8, seed: 1}}
  - {name: eval-hole-world-128-noest-pc8-ft-shape100-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-noest-pc8-ft-shape100-s1}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-noest-pc8-ft-shape100-s2, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_hole_estimate: false, hole_memory: false, with_proprio: true, with_ft: true,
              z_components: 8, seed: 2}}
  - {name: eval-hole-world-128-noest-pc8-ft-shape100-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-noest-pc8-ft-shape100-s2}, config: *eval, runtime: *workers}
  # the other lead on the fixed point, one change from the pc8 rows: less exploration noise from the start (log std
  # -1.5 instead of -0.5), so that the policy learns to search with its mean rather than by its noise
  - {name: pol-hole-world-128-mem-pc8-ft-lowstd-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, log_std_init: -1.5}}
  - {name: eval-hole-world-128-mem-pc8-ft-lowstd-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-lowstd-shape100-s0}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-lowstd-shape100-s1, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, log_std_init: -1.5, seed: 1}}
  - {name: eval-hole-world-128-mem-pc8-ft-lowstd-shape100-s1, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-lowstd-shape100-s1}, config: *eval, runtime: *workers}
  - {name: pol-hole-world-128-mem-pc8-ft-lowstd-shape100-s2, kind: train-policy, inputs: {model: repr-hole-world-128},
     config: {<<: *policy128, with_proprio: true, with_ft: true, z_components: 8, log_std_init: -1.5, seed: 2}}
  - {name: eval-hole-world-128-mem-pc8-ft-lowstd-shape100-s2, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-lowstd-shape100-s2}, config: *eval, runtime: *workers}
  # seed 1 at 2,000 episodes completes 74 % of its last training episodes (actions drawn) and 14 / 50
  # deterministically: the same 50 placements with its actions drawn
  - {name: eval-hole-world-128-mem-pc8-ft-shape100-e2000-s1-stochastic, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-pc8-ft-shape100-e2000-s1}, config: {<<: *eval, stochastic: true},
     runtime: *workers}
  # the same 50 placements with the actions drawn (--stochastic): the policy without z completes 32 % of its last
  # 50 training episodes and 6 / 50 deterministically
  - {name: eval-hole-world-128-mem-noz-shape100-s0-stochastic, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-noz-shape100-s0}, config: {<<: *eval, stochastic: true}, runtime: *workers}
  - {name: eval-hole-world-128-mem-shape100-s0-stochastic, kind: eval,
     inputs: {policy: pol-hole-world-128-mem-shape100-s0}, config: {<<: *eval, stochastic: true}, runtime: *workers}
  # why one seed in three: the hole head's error on the states each policy visits (seed 0 completes 20 / 50,
  # seed 2 none), with probe-hole-world-128's error on fresh exploration beside them
  - {name: probe-hole-world-128-onpolicy-s0, kind: probe,
     inputs: {model: repr-hole-world-128, policy: pol-hole-world-128-mem-shape100-s0}, config: *probe_on}
  - {name: probe-hole-world-128-onpolicy-s2, kind: probe,
     inputs: {model: repr-hole-world-128, policy: pol-hole-world-128-mem-shape100-s2}, config: *probe_on}

  # --- next (not run yet): the 128 px row's control for the resolution: the same 1,200 placements (the same
  # episodes of the same seed) at 64 px, the same head, epochs and policy, so that the image size is the only
  # change between its rows and the 128 px ones
  - name: collect-1200-64
    kind: collect
    config: {policy: explore, pegs: [square], episodes: 1200, seed: 0, first_episode: 2000, max_steps: 200,
             settle_steps: 5, image_size: 64, explore_steps: [0, 30]}
    runtime: {workers: 2}
  - {name: label-1200-64, kind: label, inputs: {dataset: collect-1200-64},
     config: {alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}}}
  - {name: push-1200-64, kind: push, inputs: {dataset: label-1200-64}}
  - name: repr-hole-world-1200-64
    kind: train-repr
    inputs: {dataset: push-1200-64}
    config:
      <<: *repr
      epochs: 3
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0,
              hole_frame: world}
  - {name: probe-hole-world-1200-64, kind: probe, inputs: {model: repr-hole-world-1200-64}, config: *probe}
  - {name: pol-hole-world-1200-64-mem-shape100-s0, kind: train-policy, inputs: {model: repr-hole-world-1200-64},
     config: {<<: *policy, shaping: 100.0, with_hole_estimate: true, hole_memory: true}}
  - {name: eval-hole-world-1200-64-mem-shape100-s0, kind: eval,
     inputs: {policy: pol-hole-world-1200-64-mem-shape100-s0}, config: *eval, runtime: *workers}

  # --- next (not run yet): the merged data trained twice as long (8 epochs: repr-hole-dagger1 spread repr-hole's
  # gradient steps over twice the frames and lost 0.6-3 mm on the probe's states), and round 2: the round-1
  # policy explores 400 more placements (episodes 800-1199), merged with round 1's 800
  - name: repr-hole-dagger1-e8
    kind: train-repr
    inputs: {dataset: push-dagger1}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0}
  - {name: probe-hole-dagger1-e8-onpolicy, kind: probe,
     inputs: {model: repr-hole-dagger1-e8, policy: pol-hole-shape100-s0}, config: *probe_on}
  - name: collect-dagger2
    kind: collect
    inputs: {policy: pol-hole-dagger1-shape100-s0}
    config: {policy: explore, pegs: [square], episodes: 400, seed: 0, first_episode: 800, max_steps: 200,
             settle_steps: 5, image_size: 64, explore_steps: [20, 150]}
    runtime: {workers: 2}
  - name: merge-dagger2
    kind: merge
    inputs: {dataset: push-dagger1, add: collect-dagger2}
    config: {alignment: {min_shift: 2, max_shift: 20, min_distance_mm: 30}}
  - {name: push-dagger2, kind: push, inputs: {dataset: merge-dagger2}}
  - name: repr-hole-dagger2
    kind: train-repr
    inputs: {dataset: push-dagger2}
    config:
      <<: *repr
      model: {image_size: 64, z_dim: 128, fusion: concat, modalities: [rgb, depth, ft, proprio], hole_weight: 1.0}
  - {name: probe-hole-dagger2-onpolicy, kind: probe,
     inputs: {model: repr-hole-dagger2, policy: pol-hole-dagger1-shape100-s0}, config: *probe_on}
  - {name: pol-hole-dagger2-shape100-s0, kind: train-policy, inputs: {model: repr-hole-dagger2},
     config: {<<: *policy, shaping: 100.0}}
  - {name: eval-hole-dagger2-shape100-s0, kind: eval, inputs: {policy: pol-hole-dagger2-shape100-s0}, config: *eval,
     runtime: *workers}
