# Every shipped expert and gate, and how each is trained from the project's own demonstrations:
# python3 -m omnid_train.pipeline reads this file (docs/training.md, "The pipeline"). Fixed seeds
# throughout; every step resumes where it stopped.
#
# demos:   NAME: {task, episodes, seed, robot, camera_size, randomize} -> runs/data/NAME.hdf5
#          (omnid-sim demos --masks: every demo records each camera's semantic mask; the masks
#          change no image and no random stream).
# experts: NAME: {data, modality, cameras, objective, init_from, distill_from, freeze_encoder, args,
#          stages, after}. stages, in order:
#            {steps: N}              a cosine schedule to N (resuming the run's checkpoint; a
#                                    second {steps: M} resumes it on a new M-step schedule)
#            {steps: N, stop_at: S}  the same schedule stopped after step S
#            {warm: N}               a new N-step run in runs/train/NAME.warm warm-started from the
#                                    run before (--init-from: the LR warms up again, the optimizer
#                                    starts fresh); later stages resume that run
#          export_at: S ships the final run's at_S/ export (--export-every) instead of its end.
#          init_from / distill_from name another expert of this file (its exported folder) or a
#          folder; the expert waits for it. {models} in args is the models folder. The first stage
#          of an expert with no init_from gets --modality and --cameras.
# gates:   NAME: {task, experts, policy, demos, steps, robot} -> a learned gate (python3 -m
#          omnid_train.gate) over those experts, on `demos` successful episodes of every variant
#          (seeds 3000, 3100, ...; mask_noise too when an expert reads masks; robot: arm records
#          them on the arm, runs/data/arm_<task>_gate_*). The expert names are those `policy` gives
#          the folders.
#
# Why each expert has its steps (the loss curves are in config/models/<expert>/loss.png; the
# closed-loop figures in docs/results.md):
# - steps are below omnid_train's defaults so the first six train in one working day on the
#   2-core machine. stack_state gets 2000: lift_state's loss was flat from 2000 (0.053) to 4000.
# - lift_rgb resumes to 5000: at 2000 its loss was still falling and its first chunk landed a median
#   6.6 cm from the cube (the probe, docs/training.md); at 5000, 1.0 cm. stack_rgb and stack_pc the
#   same to 6000 (stack_rgb's picks went from 2 to 29 of 350 episodes).
# - the stack experts trained before the mask experts read the first 200 of the 300 stack demos
#   (--max-demos 200): the same episodes.
# - lift_bev is what shipped: a 3000-step schedule a session's time limit stopped at step 1077, a
#   warm restart of 1800 steps, then that run resumed on a 3300-step schedule (docs/results.md, "BEV
#   expert").
# - stack_bev: lift_bev's weights trained on stack with the proprio range refit and stack_mask_pad's
#   action range (so the two compose), stack_mask_pad's windows (--pad-after 15); 1500 steps, then
#   300 more with stack_mask_pad's action range (the first run's, fitted to all 300 demos, differed
#   by 9e-5 m in one bound and the server refused to compose them).
# - lift_mask / stack_mask: the RGB experts with semantic masks as input channels, warm-started
#   (colour filters kept, mask channels from zero). stack_mask_pad: stack_mask with windows to each
#   episode's last frame (--pad-after 15 = horizon - 1: a stack demo ends on the release, so with the
#   default pad the 7 frames before it were never an observation and stack_mask never let go);
#   2000 steps (27/50 stacked), then warm to 4000 (36/50).
# - lift_rgb_dit: lift_rgb's encoders on the diffusion transformer, from scratch; the shipped
#   expert is the export at step 1000 of this 1500-step schedule, where a session's time ran out.
# - lift_rgb_dual: Imit-Diff's dual resolution (each view also at 168 x 168, fused FPN-style; an 80
#   crop), on the lift demos rendered at 168; 500 steps.
# - the few-step experts keep their parent's observation encoder frozen and train the network:
#   EDM teachers warm-started from the 50-step experts, consistency students distilled from them,
#   rectified-flow experts warm-started (docs/training.md, "Few-step experts").
# - stack_mask_rand: stack_mask_pad trained on demos whose appearance is randomized every episode
#   (textures, colours, lights; --randomize appearance) with colour jitter (issue 35).
# - the arm_* experts: the gripper's experts trained on the arm's demonstrations (the same
#   action, another body in the views), then their consistency students (issue 35).
demos:
  lift: {task: lift, episodes: 120, seed: 1000}
  stack: {task: stack, episodes: 300, seed: 1000}
  lift_hires: {task: lift, episodes: 120, seed: 1000, camera_size: "front=168,wrist=168"}
  stack_rand: {task: stack, episodes: 300, seed: 1000, randomize: appearance}
  arm_lift: {task: lift, robot: arm, episodes: 120, seed: 1000}
  lift_more: {task: lift, episodes: 480, seed: 5000}
  arm_stack: {task: stack, robot: arm, episodes: 150, seed: 1000}
  arm_lift_more: {task: lift, robot: arm, episodes: 480, seed: 5000}

experts:
  lift_state: {data: lift, modality: state, stages: [{steps: 4000}]}
  lift_pc: {data: lift, modality: pointcloud, cameras: [front, side], stages: [{steps: 3000}]}
  lift_rgb:
    data: lift
    modality: rgb
    cameras: [front, wrist]
    stages: [{steps: 2000}, {steps: 5000}]
  stack_state: {data: stack, modality: state, args: [--max-demos, 200], stages: [{steps: 2000}]}
  stack_pc:
    data: stack
    modality: pointcloud
    cameras: [front, side]
    args: [--max-demos, 200]
    stages: [{steps: 3000}, {steps: 6000}]
  stack_rgb:
    data: stack
    modality: rgb
    cameras: [front, wrist]
    args: [--max-demos, 200]
    stages: [{steps: 2000}, {steps: 6000}]
  lift_bev:
    data: lift
    modality: bev
    cameras: [front, side, wrist]
    stages: [{steps: 3000, stop_at: 1077}, {warm: 1800}, {steps: 3300}]
  stack_bev:
    data: stack
    init_from: lift_bev
    args: [--refit-normalization, --pad-after, 15, --action-normalization-from, "{models}/stack_mask_pad"]
    after: [stack_mask_pad]
    stages: [{steps: 1500}, {warm: 300}]
  lift_mask:
    data: lift
    init_from: lift_rgb
    args: [--mask-labels, 1]
    stages: [{steps: 1000}]
  stack_mask:
    data: stack
    init_from: stack_rgb
    args: [--mask-labels, 2]
    stages: [{steps: 3500}]
  lift_rgb_dit:
    data: lift
    modality: rgb
    cameras: [front, wrist]
    args: [--backbone, transformer, --threads, 1]
    stages: [{steps: 1500}]
  stack_mask_pad:
    data: stack
    init_from: stack_mask
    args: [--pad-after, 15]
    stages: [{steps: 2000}, {steps: 4000}]
  # Issue 36: lift_bev trained on from the shipped expert with the fused sampling kernel and its
  # backbone frozen (2.7x the windows per second of a full step: docs/results.md, "BEV at parity"),
  # 6000 steps at batch 32 (192 k windows; 332 k in all against lift_rgb's 320 k), an export every
  # 1000 steps for the curve of success against windows.
  lift_bev_long:
    data: lift
    init_from: lift_bev
    args: [--freeze-backbone, --export-every, 1000]
    stages: [{steps: 6000}]
  # lift_bev_long's success peaked at 204 k windows and fell while its probe on the training demos
  # kept improving (docs/results.md, "BEV at parity"): the same start on 4x the demonstrations
  # (480 on seeds from 5000; the action and proprio ranges kept, so it composes with lift_rgb).
  lift_bev_more:
    data: lift_more
    init_from: lift_bev
    args: [--freeze-backbone, --export-every, 500]
    stages: [{steps: 2500}]
  # stack_bev the same way: the shipped expert (its action range is stack_mask_pad's, so they
  # compose), windows to each demo's end, backbone frozen, 3000 steps (96 k windows).
  stack_bev_long:
    data: stack
    init_from: stack_bev
    args: [--freeze-backbone, --pad-after, 15, --export-every, 1000]
    stages: [{steps: 3000}]
  lift_rgb_dual:
    data: lift_hires
    init_from: lift_rgb
    args: [--hires-factor, 2, --crop, 80x80]
    stages: [{steps: 500}]

  # Few-step experts (formerly scripts/train-fewstep.sh).
  lift_pc_edm: {data: lift, objective: edm, init_from: lift_pc, freeze_encoder: true, stages: [{steps: 3000}]}
  lift_rgb_edm: {data: lift, objective: edm, init_from: lift_rgb, freeze_encoder: true, stages: [{steps: 2000}]}
  lift_pc_cm:
    {data: lift, objective: consistency, distill_from: lift_pc_edm, freeze_encoder: true, stages: [{steps: 2000}]}
  lift_rgb_cm:
    {data: lift, objective: consistency, distill_from: lift_rgb_edm, freeze_encoder: true, stages: [{steps: 2000}]}
  lift_pc_flow: {data: lift, objective: flow, init_from: lift_pc, freeze_encoder: true, stages: [{steps: 1500}]}
  lift_rgb_flow: {data: lift, objective: flow, init_from: lift_rgb, freeze_encoder: true, stages: [{steps: 1500}]}
  lift_rgb_dit_edm:
    data: lift
    objective: edm
    init_from: lift_rgb
    freeze_encoder: true
    args: [--backbone, transformer]
    stages: [{steps: 4000}]
  lift_rgb_dit_cm:
    {data: lift, objective: consistency, distill_from: lift_rgb_dit_edm, freeze_encoder: true, stages: [{steps: 2000}]}

  # Appearance randomization (issue 35).
  stack_mask_rand:
    data: stack_rand
    init_from: stack_mask_pad
    args: [--pad-after, 15, --color-jitter, "0.3,0.3,0.3,0.03"]
    stages: [{steps: 3000}]
  # stack_mask_rand lost nominal (36 -> 15 of 50) for its 16 / 16 on background / object_color: the
  # same start on the nominal and the randomized demos together (600 episodes), and a twin that
  # also blanks the colours of 30 % of the frames in training (--rgb-dropout) so that it learns to
  # place the cubes from their masks alone where the colours mislead; its shifted cells still rose
  # at 3000 steps (docs/results.md, "stack_mask_mixed"), so it went on to 5000, 9000 and 12000
  # (shipped: 36 / 27 / 33 of 50 on nominal / background / object_color; "stack_mask_mixed_drop to
  # 12000 steps").
  stack_mask_mixed:
    data: [stack, stack_rand]
    init_from: stack_mask_pad
    args: [--pad-after, 15, --color-jitter, "0.3,0.3,0.3,0.03", --export-every, 1000]
    stages: [{steps: 3000}]
  stack_mask_mixed_drop:
    data: [stack, stack_rand]
    init_from: stack_mask_pad
    args: [--pad-after, 15, --color-jitter, "0.3,0.3,0.3,0.03", --rgb-dropout, 0.3, --export-every, 1000]
    stages: [{steps: 3000}, {steps: 5000}, {steps: 9000}, {steps: 12000}]

  # The arm (issue 35): the gripper's experts trained on the arm's demonstrations.
  arm_lift_rgb_dit_edm: {data: arm_lift, objective: edm, init_from: lift_rgb_dit_edm, stages: [{steps: 600}]}
  # The arm expert trained on: 33/50 after 600 steps (38 k windows) on 120 demos; the same start on
  # 480 new arm demos (seeds from 5000) for 3000 steps (192 k windows), an export every 500 for the
  # curve (docs/results.md, "The arm"). Its point-cloud partner: the gripper's rectified-flow
  # point-cloud expert trained on the same demos, encoder not frozen (the arm is in the cloud).
  arm_lift_rgb_dit_edm_more:
    data: arm_lift_more
    objective: edm
    init_from: arm_lift_rgb_dit_edm
    args: [--export-every, 500]
    stages: [{steps: 3000}]
  arm_lift_pc_flow:
    data: arm_lift_more
    objective: flow
    init_from: lift_pc_flow
    args: [--export-every, 500]
    stages: [{steps: 1500}]
  # And the RGB partner in the same family (rectified flow, so the two compose and gate: the
  # gripper's lift_rgb_flow trained on the arm's demos, encoder not frozen).
  arm_lift_rgb_flow:
    data: arm_lift_more
    objective: flow
    init_from: lift_rgb_flow
    args: [--export-every, 500]
    stages: [{steps: 1500}]
  arm_lift_pc_edm: {data: arm_lift, objective: edm, init_from: lift_pc_edm, stages: [{steps: 1000}]}
  arm_lift_rgb_dit_cm:  # the student of the arm's stronger teacher, on its demos
    data: arm_lift_more
    objective: consistency
    distill_from: arm_lift_rgb_dit_edm_more
    freeze_encoder: true
    args: [--export-every, 350]
    stages: [{steps: 700}]
  arm_lift_pc_cm:
    {data: arm_lift, objective: consistency, distill_from: arm_lift_pc_edm, freeze_encoder: true, stages: [{steps: 700}]}
  # Stack on the arm: the gripper's stack_mask_pad (19/50 zero-shot on the arm) trained on 150 arm
  # stack demos in its own family (DDPM, DDIM 10), windows to each demo's end as its parent's.
  arm_stack_mask_pad:
    data: arm_stack
    init_from: stack_mask_pad
    args: [--pad-after, 15, --export-every, 400]
    stages: [{steps: 800}]
  arm_stack_mask_edm:
    data: arm_stack
    objective: edm
    init_from: stack_mask_pad
    args: [--pad-after, 15, --export-every, 350]
    stages: [{steps: 1500}]
  arm_stack_mask_cm:
    data: arm_stack
    objective: consistency
    distill_from: arm_stack_mask_edm
    freeze_encoder: true
    args: [--pad-after, 15]
    stages: [{steps: 800}]

gates:
  lift_gate: {task: lift, experts: [lift_pc, lift_rgb], policy: lift, demos: 10, steps: 500}
  stack_gate: {task: stack, experts: [stack_pc, stack_rgb], policy: stack, demos: 10, steps: 500}
  stack_mask_pad_gate:
    {task: stack, experts: [stack_pc, stack_mask_pad], policy: stack_mask_pad, demos: 10, steps: 500}
  lift_bev_gate: {task: lift, experts: [lift_pc, lift_rgb, lift_bev], policy: lift_bev, demos: 10, steps: 200}
  # The same gate over the BEV expert trained on 4x the demos (issue 36; policy lift_bev_more_gated).
  lift_bev_more_gate:
    {task: lift, experts: [lift_pc, lift_rgb, lift_bev_more], policy: lift_bev_more, demos: 10, steps: 200}
  # The arm's flow experts gated (lift_gate's recipe, on demos the arm recorded under every variant).
  arm_lift_flow_gate:
    {task: lift, robot: arm, experts: [arm_lift_pc_flow, arm_lift_rgb_flow], policy: arm_lift_flow, demos: 10, steps: 300}
  stack_bev_gate:
    {task: stack, experts: [stack_mask_pad, stack_bev], policy: stack_bev, demos: 10, steps: 200}
  # The nominal stack expert and the shift-robust one (issue 35), gated (policy stack_shift_gated).
  stack_shift_gate:
    {task: stack, experts: [stack_mask_pad, stack_mask_mixed_drop], policy: stack_shift, demos: 10, steps: 500}
