# 2D3D-MatchNet-like baseline (separate 2D CNN + max-pool + MLP branches for images and
# range projections, no transfer: stage 1 is skipped) on the campus `small` preset. It is
# ~4x cheaper per tuple than i3dLoc, so it gets more epochs in a smaller budget.
model:
  name: twobranch
  cnn: {backbone: small, channels: [16, 32, 64]}
  twobranch_dim: 256
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10}
descriptor_stage: {epochs: 30, batch_size: 8, lr: 0.0005}
augment: {enabled: false}  # jitter lowered NetVLAD recall 28.7% -> 13.5% on campus_small
seed: 0
threads: 1
