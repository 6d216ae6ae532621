"""Losses of i3dLoc as pure functions of tensors: L_Joint = L_Transfer + L_Domain + L_View.

Distances ``d`` are Euclidean between L2-normalized vectors (so d is in [0, 2]); every hinge
term is averaged over the batch and over all (positive, negative) pairs of a tuple.

Tuples: ``S = [S_a, {S_rot}, {S_pos}, {S_neg}]`` with, per batch element, the anchor
descriptor ``[B x D]``, its R rotated (yaw) versions ``[B x R x D]``, P positives (nearby
places) ``[B x P x D]`` and N negatives (other places) ``[B x N x D]``, in one domain for
L_View (apply it to the image and the LiDAR tuples and sum) or across domains for L_Domain.

Interpretation of the margins (the paper names them, these are our reading of their roles):
    L_View = hinge(lambda_2 + d(a, rot) - d(a, neg)) + hinge(lambda_3 + d(a, pos) - d(a, neg))
    L_Domain = hinge(lambda_4 + d(x_a, y_a) - d(x_a, y_neg))
             + hinge(lambda_5 + d(x_a, y_pos) - d(x_a, y_neg))
with x image descriptors and y LiDAR descriptors of the same tuple.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F

from .config import LossConfig


def distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Euclidean distance of ``a [B x D]`` to each of ``b [B x P x D]`` -> ``[B x P]``."""
    if a.ndim != 2 or b.ndim != 3 or b.shape[0] != a.shape[0] or b.shape[2] != a.shape[1]:
        raise ValueError(
            f"expected a [B x D] and b [B x P x D], got {list(a.shape)}, {list(b.shape)}"
        )
    sq = (a[:, None, :] - b).pow(2).sum(dim=-1)
    return sq.clamp_min(1e-12).sqrt()  # clamp: finite gradient at d = 0


def triplet_hinge(
    anchor: torch.Tensor, positives: torch.Tensor, negatives: torch.Tensor, margin: float
) -> torch.Tensor:
    """Mean over ``[B x P x N]`` of ``max(0, margin + d(a, p) - d(a, n))``.

    Args:
        anchor: ``[B x D]``; positives: ``[B x P x D]``; negatives: ``[B x N x D]``.
    Returns:
        scalar tensor.
    """
    d_pos = distance(anchor, positives)  # [B, P]
    d_neg = distance(anchor, negatives)  # [B, N]
    return F.relu(margin + d_pos[:, :, None] - d_neg[:, None, :]).mean()


def view_loss(
    anchor: torch.Tensor,
    rotated: torch.Tensor | None,
    positives: torch.Tensor | None,
    negatives: torch.Tensor,
    margin_rot: float = 0.5,
    margin_pos: float = 1.0,
) -> torch.Tensor:
    """L_View in one domain: rotated versions and positives closer to the anchor than negatives.

    Args:
        anchor: ``[B x D]``; rotated: ``[B x R x D]`` or None; positives: ``[B x P x D]``
        or None; negatives: ``[B x N x D]``; margins lambda_2, lambda_3.
    Returns:
        scalar tensor.
    """
    loss = anchor.new_zeros(())
    if rotated is not None:
        loss = loss + triplet_hinge(anchor, rotated, negatives, margin_rot)
    if positives is not None:
        loss = loss + triplet_hinge(anchor, positives, negatives, margin_pos)
    return loss


def domain_loss(
    image_anchor: torch.Tensor,
    lidar_anchor: torch.Tensor,
    lidar_positives: torch.Tensor | None,
    lidar_negatives: torch.Tensor,
    margin_same: float = 0.5,
    margin_pos: float = 1.0,
) -> torch.Tensor:
    """L_Domain: an image descriptor is closer to LiDAR descriptors of its place than of others.

    Args:
        image_anchor: ``[B x D]`` image descriptors; lidar_anchor: ``[B x D]`` LiDAR
        descriptors of the same places (paired); lidar_positives: ``[B x P x D]`` LiDAR
        descriptors of nearby places or None; lidar_negatives: ``[B x N x D]`` of other
        places; margins lambda_4, lambda_5.
    Returns:
        scalar tensor.
    """
    loss = triplet_hinge(image_anchor, lidar_anchor[:, None], lidar_negatives, margin_same)
    if lidar_positives is not None:
        loss = loss + triplet_hinge(image_anchor, lidar_positives, lidar_negatives, margin_pos)
    return loss


# --------------------------------------------------------------------------- transfer


def recon_loss(
    x: torch.Tensor,
    image_recon: torch.Tensor,
    range_pred: torch.Tensor,
    y: torch.Tensor | None,
    weight_image: float = 1.0,
    weight_range: float = 1.0,
) -> torch.Tensor:
    """L_Recon = w_img |x - x_hat|_1 + w_range |y_hat - y|_1 (means over pixels).

    The range term is supervised on paired data (image and projection from the same pose),
    as the transfer is trained in the paper; empty pixels (y = 0) count too, so the decoder
    learns where the map has no returns. Pass ``y=None`` for unpaired images.

    Args:
        x: ``[B x 3 x sH x sW]`` images (``s``: the model's image scale, area-averaged to
            the reconstruction's size); image_recon ``[B x 3 x H x W]``; range_pred, y:
            ``[B x 1 x H x W]``.
    """
    if x.shape[-1] != image_recon.shape[-1]:
        x = F.avg_pool2d(x, x.shape[-1] // image_recon.shape[-1])
    loss = weight_image * F.l1_loss(image_recon, x)
    if y is not None:
        loss = loss + weight_range * F.l1_loss(range_pred, y)
    return loss


def gan_generator_loss(disc_fake: torch.Tensor, kind: str = "lsgan") -> torch.Tensor:
    """Generator side of L_GAN on D_beta logits of predictions ``[B x 1 x h x w]``."""
    if kind == "lsgan":
        return (disc_fake - 1).pow(2).mean()
    if kind == "bce":  # non-saturating
        return F.binary_cross_entropy_with_logits(disc_fake, torch.ones_like(disc_fake))
    raise ValueError(f"unknown GAN loss {kind!r} (lsgan, bce)")


def gan_discriminator_loss(
    disc_real: torch.Tensor, disc_fake: torch.Tensor, kind: str = "lsgan"
) -> torch.Tensor:
    """Discriminator side of L_GAN: real projections -> 1, predictions -> 0.

    Args:
        disc_real: D_beta(y); disc_fake: D_beta(y_hat.detach()); both ``[B x 1 x h x w]``.
    """
    if kind == "lsgan":
        return 0.5 * ((disc_real - 1).pow(2).mean() + disc_fake.pow(2).mean())
    if kind == "bce":
        real = F.binary_cross_entropy_with_logits(disc_real, torch.ones_like(disc_real))
        fake = F.binary_cross_entropy_with_logits(disc_fake, torch.zeros_like(disc_fake))
        return 0.5 * (real + fake)
    raise ValueError(f"unknown GAN loss {kind!r} (lsgan, bce)")


def mi_triplet_loss(
    z_geometry: torch.Tensor,
    z_geometry_lidar: torch.Tensor,
    z_condition: torch.Tensor,
    margin: float = 0.5,
) -> torch.Tensor:
    """L_M = mean max(0, lambda_1 + d(z_G, z_hat_G) - d(z_G, z_C)) on flattened, L2 codes.

    Args:
        z_geometry, z_geometry_lidar, z_condition: ``[B x C_z x h x w]`` each (same shape).
    """
    if not (z_geometry.shape == z_geometry_lidar.shape == z_condition.shape):
        raise ValueError(
            "L_M needs codes of one shape, got "
            f"{list(z_geometry.shape)}, {list(z_geometry_lidar.shape)}, {list(z_condition.shape)}"
        )
    g, gl, c = (
        F.normalize(z.flatten(1), dim=-1) for z in (z_geometry, z_geometry_lidar, z_condition)
    )
    return triplet_hinge(g, gl[:, None], c[:, None], margin)


def condition_loss(condition_logits: torch.Tensor, condition_labels: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the condition classifier: logits ``[B x K]``, labels ``[B]`` int64."""
    return F.cross_entropy(condition_logits, condition_labels)


def transfer_loss(
    outputs: Mapping[str, torch.Tensor],
    x: torch.Tensor,
    y: torch.Tensor | None,
    condition_labels: torch.Tensor | None,
    config: LossConfig,
) -> dict[str, torch.Tensor]:
    """L_Transfer of the generator side, with the terms ``config.transfer_terms`` switches on.

    Args:
        outputs: ``CrossDomainTransfer.forward(x, y)`` (``I3dLoc.transfer_forward``).
        x: ``[B x 3 x H x W]``; y: ``[B x 1 x H x W]`` paired projections (needed for L_M)
        or None; condition_labels: ``[B]`` int64 (needed for the ``full`` terms) or None.
    Returns:
        ``{"recon", ["gan"], ["mi"], ["condition"], "total"}`` scalar tensors (weighted).
        The discriminator has its own loss (``gan_discriminator_loss``) and optimizer step.
    """
    terms = {
        "recon": recon_loss(
            x,
            outputs["image_recon"],
            outputs["range_pred"],
            y,
            config.weight_recon_image,
            config.weight_recon_range,
        )
    }
    if config.uses_gan:
        terms["gan"] = config.weight_gan * gan_generator_loss(outputs["disc_fake"], config.gan_kind)
    if config.uses_mi:
        if "z_geometry_lidar" not in outputs:
            raise ValueError("L_M needs the paired projections y (transfer_forward(x, y))")
        terms["mi"] = config.weight_mi * mi_triplet_loss(
            outputs["z_geometry"],
            outputs["z_geometry_lidar"],
            outputs["z_condition"],
            config.margin_mi,
        )
    if config.uses_condition:
        if condition_labels is None:
            raise ValueError("transfer_terms 'full' needs condition_labels [B]")
        terms["condition"] = config.weight_condition * condition_loss(
            outputs["condition_logits"], condition_labels
        )
    terms["total"] = sum(terms.values())
    return terms


def joint_loss(
    transfer_total: torch.Tensor | None,
    domain: torch.Tensor,
    view: torch.Tensor,
    config: LossConfig,
) -> torch.Tensor:
    """L_Joint = w_t L_Transfer + w_d L_Domain + w_v L_View (``transfer_total`` None: none)."""
    loss = config.weight_domain * domain + config.weight_view * view
    if transfer_total is not None:
        loss = loss + config.weight_transfer * transfer_total
    return loss


def distill_loss(
    desc_image: torch.Tensor,
    desc_range: torch.Tensor,
    excluded: torch.Tensor,
    temperature: float,
    target: torch.Tensor | None = None,
) -> torch.Tensor:
    """InfoNCE of image descriptors against range descriptors: row ``i``'s positive is
    ``desc_range[target[i]]`` (its own place), the others are negatives except where
    ``excluded`` (the same place seen again: another sample close by).

    Args:
        desc_image: ``[B x D]`` and desc_range: ``[N x D]``, L2-normalized (the batch's own
            projections, N = B, or a bank of every sample's); ``excluded``: ``[B x N]``
            bool, False at the targets; ``temperature``: of the cosine similarities;
            ``target``: ``[B]`` indices into ``desc_range`` (None: ``arange(B)``).
    Returns:
        scalar tensor (mean cross-entropy over the rows).
    """
    logits = (desc_image @ desc_range.T) / temperature
    logits = logits.masked_fill(excluded, float("-inf"))
    if target is None:
        target = torch.arange(len(logits), device=logits.device)
    return F.cross_entropy(logits, target)
