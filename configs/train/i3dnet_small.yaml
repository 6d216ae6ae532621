# i3d-Net (i3dLoc's transfer + a 2D CNN + NetVLAD head, no spherical CNN) on the campus
# `small` preset; same stages and budget as i3dloc_small.
model:
  name: i3dnet
  cnn: {backbone: small, channels: [16, 32, 64]}
  netvlad: {clusters: 16}
loss:
  transfer_terms: full
  weight_domain: 2.0  # cross-domain retrieval is the goal; in-domain L_View is easy
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10}
transfer_stage: {epochs: 8, samples_per_epoch: 1800, batch_size: 16, lr: 0.001}
descriptor_stage: {epochs: 12, batch_size: 8, lr: 0.001}
seed: 0
threads: 1
