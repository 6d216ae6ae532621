"""NetVLAD's k-means initialization, and descriptors of all training samples (for mining).

NetVLAD (Arandjelovic et al.) starts its clusters at k-means centres of local features of
training images; with random centres most features fall into a few clusters and the
descriptors of different places start out nearly alike. ``init_netvlad_clusters`` runs the
feature extractor of each NetVLAD layer of a model on a few samples of its domain and sets
its centres from FAISS k-means.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from ..models.base import DescriptorModel
from ..models.baselines import CNNNetVLAD, NetVLADBaseline
from ..models.i3dloc import I3dLoc
from ..models.netvlad import NetVLAD
from ..models.spherical import SphericalNetVLAD
from .tuples import TrainingSamples

logger = logging.getLogger(__name__)


def _feature_fn(head) -> Callable[[torch.Tensor], torch.Tensor] | None:
    if isinstance(head, SphericalNetVLAD):
        return head.features
    if isinstance(head, CNNNetVLAD):
        return head.backbone
    return None


def netvlad_layers(model: DescriptorModel) -> list[tuple[NetVLAD, Callable, str]]:
    """``(layer, feature extractor, "image" | "range")`` of each NetVLAD layer of ``model``."""
    if isinstance(model, I3dLoc):  # one head shared by y_hat and y: fit it on real ranges
        heads = [(model.head, "range")]
    elif isinstance(model, NetVLADBaseline):
        heads = [(model.image_branch, "image"), (model.range_branch, "range")]
    else:
        heads = []
    return [(h.netvlad, _feature_fn(h), d) for h, d in heads if _feature_fn(h) is not None]


@torch.no_grad()
def init_netvlad_clusters(
    model: DescriptorModel,
    samples: TrainingSamples,
    device: torch.device,
    seed: int = 0,
    n_inputs: int = 64,
    max_features: int = 20000,
) -> None:
    """Set every NetVLAD layer's centres from k-means of its local features on ``n_inputs``
    random samples (random rotations) of its domain."""
    import faiss

    rng = np.random.default_rng(seed)
    idx = rng.choice(len(samples), min(n_inputs, len(samples)), replace=False)
    rot = rng.integers(0, samples.n_rotations, len(idx))
    for layer, features, domain in netvlad_layers(model):
        batch = (
            samples.image_batch(idx, rot) if domain == "image" else samples.range_batch(idx, rot)
        )
        f = features(torch.from_numpy(batch).to(device=device, dtype=model.dtype))
        f = F.normalize(f.flatten(2).transpose(1, 2).reshape(-1, f.shape[1]), dim=-1)
        f = f[torch.from_numpy(rng.permutation(len(f))[:max_features])].float().cpu().numpy()
        if len(f) < layer.clusters:
            continue
        kmeans = faiss.Kmeans(f.shape[1], layer.clusters, niter=20, seed=seed, verbose=False)
        kmeans.train(np.ascontiguousarray(f))
        layer.init_clusters(torch.from_numpy(kmeans.centroids))
        logger.info("NetVLAD (%s) initialized from k-means of %d features", domain, len(f))


@torch.no_grad()
def describe_all_samples(
    model: DescriptorModel, samples: TrainingSamples, device: torch.device, batch_size: int = 64
) -> tuple[np.ndarray, np.ndarray]:
    """Image and range descriptors ``[S, D]`` each of every sample at rotation 0."""
    desc_image, desc_range = [], []
    for start in range(0, len(samples), batch_size):
        s = np.arange(start, min(len(samples), start + batch_size))
        r = np.zeros_like(s)
        x = torch.from_numpy(samples.image_batch(s, r)).to(device=device, dtype=model.dtype)
        y = torch.from_numpy(samples.range_batch(s, r)).to(device=device, dtype=model.dtype)
        desc_image.append(model.describe_images(x).float().cpu().numpy())
        desc_range.append(model.describe_ranges(y).float().cpu().numpy())
    return np.concatenate(desc_image), np.concatenate(desc_range)
