# NetVLAD baseline (separate 2D CNN + NetVLAD branches, RGB input, no transfer) on the
# procedural train worlds: the netvlad_small model with i3dloc_general's tuples and a
# comparable number of tuples, for the same-data comparison of eval/bench_general.py.
model:
  name: netvlad
  cnn: {backbone: small, channels: [16, 32, 64]}  # as netvlad_small
  netvlad: {clusters: 16}                          # as netvlad_small
data: {d_pos_m: 5.0, d_neg_m: 20.0}  # as i3dloc_general
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10, mine_every: 3, negatives: in_batch}
descriptor_stage: {epochs: 5, samples_per_epoch: 3000, batch_size: 32, lr: 0.0005}  # the only stage
augment: {enabled: false}  # as netvlad_small (jitter lowers this baseline's recall)
seed: 0  # model initialization and sampling
threads: 1  # torch CPU threads
