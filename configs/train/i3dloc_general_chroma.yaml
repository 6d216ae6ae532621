# i3dloc_general_wide with another input to p_theta1: local-contrast luminance plus grey-world log chroma.
# Stage 3 alone, a fresh image branch onto the shipped checkpoint's frozen range head (run with
# --init i3dslam/checkpoints/i3dloc_general.pt); map databases stay valid.
model:
  name: i3dloc
  range_scale_m: 30.0  # range inputs are range / this (the shipped checkpoints' scale)
  transfer:
    input_norm: local_contrast_chroma  # luminance contrast + grey-world log chroma
    channels: [16, 32]  # transfer encoder widths (the default)
    code_channels: 16  # z_G and z_C channels (the default)
    decoder_channels: [16, 8]  # decoder widths (the default)
    image_encoder_blocks: 3  # conv blocks of p_theta1 at 1/4 resolution (wider context)
    disc_channels: [8, 16]  # discriminator widths (default 16, 32)
  spherical:
    channels: [8, 16, 32]  # spherical CNN widths (the default)
    lmax: [16, 8, 8]  # band limit per layer (default 24, 16, 8)
    grids: [[16, 32], [16, 32], [16, 32]]  # grid each layer resamples to (default 32x64 first)
loss:
  transfer_terms: recon_gan  # L_Recon + L_GAN, as i3dloc_small
  weight_recon_range: 5.0  # supervised range L1 weight, as i3dloc_small
  weight_gan: 0.02  # LSGAN weight, as i3dloc_small
data:
  sample_spacing_m: 1.0  # one sample per metre of each traversal
  rotation_step_deg: 30  # 12 cached yaw rotations per sample
  d_pos_m: 5.0  # positives: other traversals of the same world within this
  d_neg_m: 20.0  # negatives: same world beyond this, or any other world
tuples:
  n_rot: 1  # rotated versions of the anchor
  n_pos: 1  # positives per anchor
  n_neg: 2  # negatives per anchor
  mining: hard  # half the negatives from the anchor's nearest in descriptor space
  hard_pool: 10  # hard negatives drawn from this many nearest
  mine_every: 4  # re-mine every fourth epoch (all samples of ~70 worlds: minutes)
  negatives: in_batch  # negatives from the batch's other tuples: nothing encoded twice
transfer_stage: {epochs: 0, samples_per_epoch: 1500, batch_size: 32, lr: 0.002}  # stage 1: none
descriptor_stage: {epochs: 0, samples_per_epoch: 4000, batch_size: 32, lr: 0.001}  # stage 2: none
image_stage: {epochs: 40, samples_per_epoch: 4000, batch_size: 64, lr: 0.002, temperature: 0.07, weight_range_l1: 1.0,
              negatives: all_samples}  # stage 3: each image against every sample's place
augment: {enabled: true, relight_probability: 0.8, fog_probability: 0.25}  # + distance fog
init_parts: head  # --init loads the range head only
seed: 0  # weights, tuples and augmentation
threads: 1  # torch CPU threads per process (more processes: torchrun)
