# Fine-tuning a general model on a user's site: i3dslam train --init CKPT --data MYSITE
# --config finetune. Short, low learning rates; the model block must be the checkpoint's
# (here: i3dloc_general_wide's, the shipped one's); only the condition classifier may differ.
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
  d_pos_m: 5.0  # positives: other traversals within this
  d_neg_m: 20.0  # negatives: beyond this
tuples: {n_rot: 1, n_pos: 1, n_neg: 2, mining: hard, hard_pool: 10, negatives: in_batch}  # as general
transfer_stage: {epochs: 1, samples_per_epoch: 400, batch_size: 16, lr: 0.0005}  # short stage 1
descriptor_stage: {epochs: 6, batch_size: 32, lr: 0.001}  # every sample 6x, general6's lr
augment: {enabled: true, relight_probability: 0.8}  # as i3dloc_general
seed: 0  # tuples and augmentation
threads: 1  # torch CPU threads per process
