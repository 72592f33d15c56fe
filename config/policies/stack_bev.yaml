# stack_bev: OmniD's BEV expert on stack (config/models/stack_bev: lift_bev's weights trained on the
# stack demos with windows to each demo's last frame) composed with the mask expert stack_mask_pad.
# Neither reads depth. A client without masks gets stack_bev alone (the mask expert is dropped and
# the rest renormalized).
# Weights: the sweep of w_bev in 0.25, 0.5, 0.75 on nominal (seeds 20000-20049; docs/results.md,
# "stack_bev"): 0.25 was best (31, 22 and 10 of 50), below the mask expert alone (36; profile
# mask_only), and the BEV expert alone stacked 6.
name: stack_bev
experts: [stack_bev, stack_mask_pad]
weights: {stack_bev: 0.25, stack_mask_pad: 0.75}
profiles:
  bev_only: {stack_bev: 1.0}
  mask_only: {stack_mask_pad: 1.0}
sampler: {kind: ddim, steps: 10}
composition: convex
