# NetVLAD baseline (separate 2D CNN + NetVLAD branches for images and range projections,
# RGB input, no transfer: stage 1 is skipped) on the campus `small` preset; the preset of
# the shipped i3dslam/checkpoints/netvlad_small.pt. About 8 min on 2 CPU cores plus the
# sample cache. Measurements: docs/experiments.md.
model:
  name: netvlad
  cnn: {backbone: small, channels: [16, 32, 64]}  # widths of each branch's 2D CNN
  netvlad: {clusters: 16}                          # NetVLAD clusters K
# per tuple: rotated anchors, positives, negatives; hard mining draws half the negatives
# from the hard_pool nearest in descriptor space
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10}
descriptor_stage: {epochs: 30, batch_size: 8, lr: 0.0005}  # the only stage; ~4x cheaper per
                                                           #   tuple than i3dLoc's
augment: {enabled: false}        # no photometric jitter (it lowers this baseline's recall)
seed: 0                          # model initialization and sampling
threads: 1                       # torch CPU threads
