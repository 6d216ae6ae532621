# Ablation of i3dLoc (transfer terms: L_Recon + L_GAN + L_M, no condition CE) on the simulated campus `small` preset (6 train traversals, ~900 samples at 1 m).
# Budget: <= 30 min on the shared 2-core CPU (1 thread): stage 1 ~4 min, stage 2 ~15 min,
# sample cache ~4 min (once per dataset).
model:
  name: i3dloc
  transfer: {input_norm: local_contrast}  # as i3dloc_small: only the transfer terms differ
  # transfer, spherical CNN (8/16/32 channels, lmax 24/16/8) and NetVLAD (16 clusters,
  # D = 512): the ModelConfig defaults
loss:
  transfer_terms: recon_gan_mi
  # pix2pix-like balance: with weight_gan 1 the LSGAN term swamped the L1 range term
  # (range L1 stuck at 0.10 vs 0.04 in 300-400 steps on 2 campus traversals)
  weight_recon_range: 5.0
  weight_gan: 0.02
data:
  sample_spacing_m: 1.0
  rotation_step_deg: 30
  d_pos_m: 5.0
  d_neg_m: 20.0
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10}
transfer_stage: {epochs: 8, samples_per_epoch: 1800, batch_size: 16, lr: 0.002}
descriptor_stage: {epochs: 16, batch_size: 8, lr: 0.0005}
augment: {enabled: true}  # photometric jitter (brightness down to 0.05x): helps night and snow
seed: 0
threads: 1
