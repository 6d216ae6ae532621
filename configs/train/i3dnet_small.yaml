# i3d-Net (i3dLoc's transfer + a 2D CNN + NetVLAD head, no spherical CNN) on the campus
# `small` preset: the same stages as i3dloc_small.yaml, with the full L_Transfer, 16
# descriptor epochs and no relighting. Measurements: docs/experiments.md.
model:
  name: i3dnet
  cnn: {backbone: small, channels: [16, 32, 64]}  # the 2D CNN head's widths
  netvlad: {clusters: 16}                          # NetVLAD clusters K
  transfer: {input_norm: local_contrast}  # as i3dloc_small: only the head differs
loss:
  transfer_terms: full           # L_Transfer terms: L_Recon + L_GAN + L_M + condition CE
  weight_recon_range: 5.0        # weight of the supervised range L1 |y_hat - y|
  weight_gan: 0.02               # weight of the LSGAN term (pix2pix-like balance)
# per tuple: rotated anchors, positives, negatives; hard mining draws half the negatives
# from the hard_pool nearest in descriptor space
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10}
transfer_stage: {epochs: 8, samples_per_epoch: 1800, batch_size: 16, lr: 0.002}  # stage 1
descriptor_stage: {epochs: 16, batch_size: 8, lr: 0.0005}  # stage 2, cosine lr schedule
augment: {enabled: true}         # photometric jitter (brightness down to 0.05x)
seed: 0                          # model initialization and sampling
threads: 1                       # torch CPU threads
