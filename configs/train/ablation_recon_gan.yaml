# Ablation of i3dLoc on the campus `small` preset: transfer terms L_Recon + L_GAN; otherwise
# as i3dloc_small.yaml, but with 16 descriptor epochs and no relighting. About 20 min on
# 2 CPU cores (1 thread). Measurements: docs/experiments.md.
model:
  name: i3dloc
  # the image encoder sees luminance divided by its local standard deviation
  transfer: {input_norm: local_contrast}  # as i3dloc_small: only the transfer terms differ
  # transfer, spherical CNN (8/16/32 channels, lmax 24/16/8) and NetVLAD (16 clusters,
  # D = 512): the ModelConfig defaults
loss:
  transfer_terms: recon_gan      # L_Transfer terms: L_Recon + L_GAN
  weight_recon_range: 5.0        # weight of the supervised range L1 |y_hat - y|
  weight_gan: 0.02               # weight of the LSGAN term (pix2pix-like balance)
data:
  sample_spacing_m: 1.0          # one training sample per this much walking
  rotation_step_deg: 30          # yaw rotations of each sample cached, in this step
  d_pos_m: 5.0                   # positives: other traversals within this distance
  d_neg_m: 20.0                  # negatives: samples farther than this
# per tuple: rotated anchors, positives, negatives; hard mining draws half the negatives
# from the hard_pool nearest in descriptor space
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10}
transfer_stage: {epochs: 8, samples_per_epoch: 1800, batch_size: 16, lr: 0.002}  # stage 1
descriptor_stage: {epochs: 16, batch_size: 8, lr: 0.0005}  # stage 2, cosine lr schedule
augment: {enabled: true}         # photometric jitter (brightness down to 0.05x)
seed: 0                          # model initialization and sampling
threads: 1                       # torch CPU threads
