# lift_dual: Imit-Diff's dual-resolution expert alone (config/models/lift_rgb_dual: lift_rgb widened
# with a 168 x 168 path per camera, fused FPN-style). omnid-sim renders front and wrist at 168 for
# it (DescribePolicy's camera sizes) and the server derives the 84 x 84 view by area resize.
name: lift_dual
experts: [lift_rgb_dual]
sampler: {kind: ddim, steps: 50}
