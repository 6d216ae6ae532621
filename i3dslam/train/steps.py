"""One training step's forward pass and losses, as modules (what DistributedDataParallel wraps).

DDP averages the gradients of the parameters a wrapped module's ``forward`` used, so each
step's whole forward, up to its scalar loss, lives in one ``forward`` here:

    TransferStep(x, y, labels)           -> L_Transfer                       (stage 1)
    JointStep(x, y, labels, counts, ...) -> L_Joint = L_Transfer + L_Domain + L_View (stage 2)
    DistillStep(x, y, excluded, ...)     -> InfoNCE onto the frozen head + L1(y_hat, y) (stage 3)

p_theta2(y) is encoded only when L_M needs it. Both also return the detached loss terms
and the range predictions y_hat of their anchors, on which the discriminator D_beta is
stepped separately (its own optimizer and wrapper).

``JointStep`` takes tuples in the order ``[anchors B, rotated B*R, positives B*P,
negatives B*N]``. With ``in_batch`` negatives (``TupleConfig.negatives``) the tuples come
without negatives (N = 0) and each anchor's negatives are chosen among the other tuples'
anchors and positives that ``neg_mask`` allows: half the hardest (nearest range
descriptors to the anchor's image descriptor), half random -- no image is encoded twice.
"""

from __future__ import annotations

import torch
from torch import nn

from ..models import DescriptorModel
from ..models.config import LossConfig
from ..models.losses import distill_loss, domain_loss, joint_loss, transfer_loss, view_loss


class TransferStep(nn.Module):
    def __init__(self, model: DescriptorModel, loss: LossConfig):
        super().__init__()
        self.model, self.loss = model, loss

    def forward(self, x: torch.Tensor, y: torch.Tensor, labels: torch.Tensor):
        """``x [B x 3 x H x W]``, ``y [B x 1 x H x W]``, labels ``[B]`` -> (total, terms,
        y_hat ``[B x 1 x H x W]`` detached)."""
        out = self.model.transfer_forward(x, y if self.loss.uses_mi else None)
        terms = transfer_loss(out, x, y, labels, self.loss)
        total = terms.pop("total")
        return total, {k: v.detach() for k, v in terms.items()}, out["range_pred"].detach()


def split_tuples(desc: torch.Tensor, B: int, R: int, P: int, N: int):
    """``[B (1 + R + P + N) x D]`` -> anchor ``[B x D]``, ``[B x R|P|N x D]`` (None if empty)."""
    D = desc.shape[1]
    a, r, p, n = torch.split(desc, [B, B * R, B * P, B * N])
    return (a, *(t.reshape(B, -1, D) if t.numel() else None for t in (r, p, n)))


def choose_negatives(
    anchor: torch.Tensor,
    candidates: torch.Tensor,
    mask: torch.Tensor,
    noise: torch.Tensor,
    n_neg: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Negatives among candidates: ``n_neg`` per anchor, the first ``ceil(n_neg / 2)`` the
    nearest allowed ones, the rest by ``noise`` (random scores), repeated when fewer are
    allowed.

    Args:
        anchor ``[B x D]``, candidates ``[C x D]`` (no gradients needed), mask ``[B x C]``
        bool (allowed), noise ``[B x C]`` uniform scores.
    Returns:
        indices ``[B' x n_neg]`` into the candidates and the ``[B']`` rows (anchors) that
        have at least one allowed candidate.
    """
    keep = mask.any(dim=1).nonzero().squeeze(1)
    mask, noise = mask[keep], noise[keep]
    n_hard = (n_neg + 1) // 2
    inf = torch.tensor(float("inf"), device=anchor.device)
    d = torch.where(mask, torch.cdist(anchor[keep], candidates), inf)
    hard = torch.argsort(d, dim=1)[:, :n_hard]
    rand = torch.argsort(torch.where(mask, noise, inf), dim=1)[:, : n_neg - n_hard]
    idx = torch.cat([hard, rand], dim=1)
    # where fewer than n_neg are allowed, repeat the allowed ones (hardest first)
    n_allowed = mask.sum(dim=1, keepdim=True)
    slot = torch.arange(n_neg, device=idx.device)[None] % n_allowed.clamp(max=n_neg)
    ordered = torch.argsort(d, dim=1)[:, :n_neg]
    idx = torch.where(n_allowed >= n_neg, idx, ordered.gather(1, slot))
    return idx, keep


class JointStep(nn.Module):
    def __init__(self, model: DescriptorModel, loss: LossConfig, n_neg: int):
        super().__init__()
        self.model, self.loss, self.n_neg = model, loss, n_neg

    def forward(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        labels: torch.Tensor,
        counts: tuple[int, int, int, int],
        neg_mask: torch.Tensor | None = None,
        neg_noise: torch.Tensor | None = None,
    ):
        """Tuples ``x [T x 3 x H x W]``, ``y [T x 1 x H x W]`` (``T = B (1 + R + P + N)``),
        anchor labels ``[B]``, ``counts = (B, R, P, N)``; in-batch negatives: ``neg_mask``
        and ``neg_noise`` ``[B x B (1 + P)]`` over the candidates (anchors, then positives).
        Returns (total, terms, anchors' y_hat ``[B x 1 x H x W]`` detached or None)."""
        B, R, P, N = counts
        model, cfg = self.model, self.loss
        terms: dict[str, torch.Tensor] = {}
        transfer_total, range_pred = None, None
        if model.has_transfer:
            out = model.transfer_forward(x[:B], y[:B] if cfg.uses_mi else None)
            t_terms = transfer_loss(out, x[:B], y[:B], labels, cfg)
            transfer_total = t_terms.pop("total")
            terms.update(t_terms)
            range_pred = out["range_pred"]
            # describe_images(x) = head(y_hat): reuse the anchors' y_hat
            desc_x = torch.cat([model.head(range_pred), model.describe_images(x[B:])])
        else:
            desc_x = model.describe_images(x)
        desc_y = model.describe_ranges(y)
        xa, xr, xp, xn = split_tuples(desc_x, B, R, P, N)
        ya, yr, yp, yn = split_tuples(desc_y, B, R, P, N)
        if neg_mask is not None:
            cand_x, cand_y = desc_x[: B * (1 + R + P)], desc_y[: B * (1 + R + P)]
            cand = torch.cat([torch.arange(B), B * (1 + R) + torch.arange(B * P)])
            cand_x, cand_y = cand_x[cand.to(x.device)], cand_y[cand.to(x.device)]
            idx, keep = choose_negatives(
                xa.detach(), cand_y.detach(), neg_mask, neg_noise, self.n_neg
            )
            if not len(keep):  # no anchor of this batch has a negative in it: no tuple loss
                zero = 0.0 * (desc_x.sum() + desc_y.sum())
                terms |= {"view": zero, "domain": zero}
                total = joint_loss(transfer_total, zero, zero, cfg)
                detached = {k: v.detach() for k, v in terms.items()}
                return total, detached, None if range_pred is None else range_pred.detach()
            xn, yn = cand_x[idx], cand_y[idx]
            xa, ya = xa[keep], ya[keep]
            xr, yr, xp, yp = (t[keep] if t is not None else None for t in (xr, yr, xp, yp))
        terms["view"] = view_loss(xa, xr, xp, xn, cfg.margin_rot, cfg.margin_pos) + view_loss(
            ya, yr, yp, yn, cfg.margin_rot, cfg.margin_pos
        )
        terms["domain"] = domain_loss(xa, ya, yp, yn, cfg.margin_domain_same, cfg.margin_domain_pos)
        total = joint_loss(transfer_total, terms["domain"], terms["view"], cfg)
        detached = {k: v.detach() for k, v in terms.items()}
        return total, detached, None if range_pred is None else range_pred.detach()


class DistillStep(nn.Module):
    """Stage 3: the image branch alone. The range head is frozen (``requires_grad`` off:
    the trainer's job); its descriptors of the paired projections are the targets that
    ``head(y_hat)`` must pick out of the batch."""

    def __init__(self, model: DescriptorModel, temperature: float, weight_range_l1: float):
        super().__init__()
        self.model, self.temperature, self.weight_range_l1 = model, temperature, weight_range_l1

    def forward(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        excluded: torch.Tensor,
        bank: torch.Tensor | None = None,
        target: torch.Tensor | None = None,
    ):
        """``x [B x 3 x H x W]``, paired ``y [B x 1 x H x W]``, ``excluded [B x N]`` (pairs
        that are no negatives); ``bank [N x D]``: the frozen head's descriptors to pick from
        and ``target [B]`` each image's own row of it (None: the batch's own ``head(y)``,
        N = B) -> (total, terms, None)."""
        if bank is None:
            with torch.no_grad():
                bank = self.model.head(y)
        range_pred = self.model.transfer.image_to_range(x)
        terms = {
            "distill": distill_loss(
                self.model.head(range_pred), bank, excluded, self.temperature, target
            ),
            "range_l1": (range_pred - y).abs().mean(),
        }
        total = terms["distill"] + self.weight_range_l1 * terms["range_l1"]
        return total, {k: v.detach() for k, v in terms.items()}, None
