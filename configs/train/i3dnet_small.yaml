# i3d-Net (i3dLoc's transfer + a 2D CNN + NetVLAD head, no spherical CNN) on the campus
# `small` preset; same stages and budget as i3dloc_small.
model:
  name: i3dnet
  cnn: {backbone: small, channels: [16, 32, 64]}
  netvlad: {clusters: 16}
  transfer: {input_norm: local_contrast}  # as i3dloc_small: only the head differs
loss:
  transfer_terms: full
  # pix2pix-like balance: with weight_gan 1 the LSGAN term swamped the L1 range term
  # (range L1 stuck at 0.10 vs 0.04 in 300-400 steps on 2 campus traversals)
  weight_recon_range: 5.0
  weight_gan: 0.02
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10}
transfer_stage: {epochs: 8, samples_per_epoch: 1800, batch_size: 16, lr: 0.002}
descriptor_stage: {epochs: 16, batch_size: 8, lr: 0.0005}
augment: {enabled: true}  # photometric jitter (brightness down to 0.05x): helps night and snow
seed: 0
threads: 1
