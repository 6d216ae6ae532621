# Seconds-scale smoke run for tests and CI on the tiny simulated datasets (not for results).
# Tiny traversals are ~10 m long: positives and negatives use short distances.
model:
  name: i3dloc
  transfer: {channels: [4, 8], code_channels: 4, decoder_channels: [4, 4], disc_channels: [4, 4]}
  spherical: {channels: [4, 8], lmax: [12, 8], grids: [[32, 64], [16, 32]]}
  cnn: {channels: [4, 8]}
  netvlad: {clusters: 4}
  twobranch_dim: 16
data:
  sample_spacing_m: 0.5
  d_pos_m: 2.0
  d_neg_m: 4.0
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 4}
transfer_stage: {epochs: 2, batch_size: 8, lr: 0.003}
descriptor_stage: {epochs: 3, batch_size: 8, lr: 0.003}
threads: 1
