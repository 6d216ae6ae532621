# i3dLoc general model at 32x32 inputs (64x64 samples pooled to it): ~3x the training
# throughput of i3dloc_general, but lower validation recall (docs/experiments.md).
model:
  name: i3dloc
  height: 32  # inputs squeezed to 32x32 (64x64 samples are pooled to it when training)
  width: 32
  range_scale_m: 30.0  # range inputs are range / this (the shipped checkpoints' scale)
  transfer:
    input_norm: local_contrast  # p_theta1 sees local-contrast-normalized luminance
    channels: [8, 16]  # transfer encoder widths (default 16, 32)
    code_channels: 8  # z_G and z_C channels (default 16)
    decoder_channels: [8, 8]  # decoder widths (default 16, 8)
    disc_channels: [8, 16]  # discriminator widths (default 16, 32)
  spherical:
    channels: [8, 16, 32]  # spherical CNN widths (the default)
    lmax: [16, 8, 8]  # band limit per layer (default 24, 16, 8)
    grids: [[16, 32], [8, 16], [8, 16]]  # grid each layer resamples to (NetVLAD on 8x16)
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
  mine_every: 3  # re-mine every third epoch (all samples: ~1 min of CPU for 70 worlds)
  negatives: in_batch  # negatives from the batch's other tuples: nothing encoded twice
transfer_stage: {epochs: 2, samples_per_epoch: 2000, batch_size: 32, lr: 0.002}  # stage 1
descriptor_stage: {epochs: 6, samples_per_epoch: 1500, batch_size: 32, lr: 0.0005}  # stage 2
augment: {enabled: true, relight_probability: 0.8, fog_probability: 0.25}  # + distance fog
seed: 0  # weights, tuples and augmentation
threads: 1  # torch CPU threads per process (more processes: torchrun)
