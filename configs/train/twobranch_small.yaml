# 2D3D-MatchNet-like baseline (separate 2D CNN + max-pool + MLP branches for images and
# range projections, no transfer: stage 1 is skipped) on the campus `small` preset.
# Measurements: docs/experiments.md.
model:
  name: twobranch
  cnn: {backbone: small, channels: [16, 32, 64]}  # widths of each branch's 2D CNN
  twobranch_dim: 256                               # descriptor size
# per tuple: rotated anchors, positives, negatives; hard mining draws half the negatives
# from the hard_pool nearest in descriptor space
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10}
descriptor_stage: {epochs: 30, batch_size: 8, lr: 0.0005}  # the only stage; ~4x cheaper per
                                                           #   tuple than i3dLoc's
augment: {enabled: false}        # no photometric jitter, as the NetVLAD baseline
seed: 0                          # model initialization and sampling
threads: 1                       # torch CPU threads
