# lift_bev_more: the BEV expert trained on 4x the lift demonstrations (config/models/lift_bev_more,
# issue 36: python3 -m omnid_train.pipeline lift_bev_more) composed with the RGB expert as the
# lift_bev policy composes its BEV expert (0.25 / 0.75). 50 episodes on seeds 20000-20049:
# 46 / 25 / 45 of 50 on nominal / background / camera_shift (docs/results.md, "BEV trained on";
# JSON in docs/results/lift_bev_more_curve/composed/).
name: lift_bev_more
experts: [{name: lift_bev, model: lift_bev_more}, lift_rgb]
weights: {lift_bev: 0.25, lift_rgb: 0.75}
profiles:
  bev_only: {lift_bev: 1.0}
  rgb_only: {lift_rgb: 1.0}
sampler: {kind: ddim, steps: 50}
composition: convex
