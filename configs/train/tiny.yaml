# Seconds-scale smoke run for tests and CI on the tiny simulated datasets (not for results).
model:
  name: i3dloc
  # every network a few channels wide
  transfer: {channels: [4, 8], code_channels: 4, decoder_channels: [4, 4], disc_channels: [4, 4]}
  spherical: {channels: [4, 8], lmax: [12, 8], grids: [[32, 64], [16, 32]]}
  cnn: {channels: [4, 8]}
  netvlad: {clusters: 4}
  twobranch_dim: 16
data:                     # tiny traversals are ~10 m long: short sample distances
  sample_spacing_m: 0.5   # one training sample per this much walking
  d_pos_m: 2.0            # positives: other traversals within this distance
  d_neg_m: 4.0            # negatives: samples farther than this
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 4}  # per tuple, as i3dloc_small
transfer_stage: {epochs: 2, batch_size: 8, lr: 0.003}    # stage 1
descriptor_stage: {epochs: 3, batch_size: 8, lr: 0.003}  # stage 2
threads: 1                # torch CPU threads
