# Fine-tuning on an indoor site (a multistory building ~16 m across, storeys ~3.5 m apart):
# finetune.yaml with the positive and negative radii that a building has (no two places 20 m
# apart). i3dslam train --init CKPT --data MYSITE --config finetune_indoor
model:
  name: i3dloc
  range_scale_m: 30.0  # range inputs are range / this (must be the checkpoint's)
  transfer:
    input_norm: local_contrast  # as i3dloc_general
    channels: [16, 32]  # as i3dloc_general_wide (the shipped image branch)
    code_channels: 16  # as i3dloc_general_wide
    decoder_channels: [16, 8]  # as i3dloc_general_wide
    image_encoder_blocks: 3  # as i3dloc_general_wide
    disc_channels: [8, 16]  # as i3dloc_general
  spherical:
    channels: [8, 16, 32]  # as i3dloc_general
    lmax: [16, 8, 8]  # as i3dloc_general
    grids: [[16, 32], [16, 32], [16, 32]]  # as i3dloc_general
loss:
  transfer_terms: recon_gan  # as i3dloc_general
  weight_recon_range: 5.0  # as i3dloc_general
  weight_gan: 0.02  # as i3dloc_general
data:
  sample_spacing_m: 1.0  # one sample per metre of each train traversal of the site
  rotation_step_deg: 30  # 12 cached yaw rotations per sample
  d_pos_m: 2.5  # positives: other traversals within this (below a storey's height)
  d_neg_m: 8.0  # negatives: beyond this (40 % of a 60 m building route's pairs)
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10, negatives: in_batch}  # as general
transfer_stage: {epochs: 1, samples_per_epoch: 400, batch_size: 16, lr: 0.0005}  # short stage 1
descriptor_stage: {epochs: 6, batch_size: 32, lr: 0.001}  # every sample 6x, general6's lr
augment: {enabled: true, relight_probability: 0.8}  # as i3dloc_general
seed: 0  # tuples and augmentation
threads: 1  # torch CPU threads per process
