"""``train``: fit a descriptor model on training samples, resumably, on one or N processes.

    samples = gather_samples(data)              # datasets (decoded once, cached) + world files
    model   = get_model(...) [+ --init weights] # fine-tuning starts from a checkpoint
    stage 1 (models with a transfer): L_Transfer on paired (image, projection), D_beta steps
    stage 2: NetVLAD k-means init, then L_Joint = L_Transfer + L_Domain + L_View on tuples,
             hard negatives re-mined from all samples' descriptors every epoch
    save_checkpoint(out_ckpt, ...)               # + loss curve PNG + resolved config

After every ``checkpoint_every`` epochs the whole run state (weights, optimizers, random
generators, loss history, epochs done) goes to ``<out_ckpt>.state``; ``train`` resumes from
it when it exists and was made with the same config, and returns at once when that state
says the run is complete. Under torchrun each rank trains on its own share of the tuples
and DistributedDataParallel averages the gradients (``distributed.py``, ``steps.py``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..config import save_config
from ..dataset import Dataset
from ..errors import ConfigError
from ..models import DescriptorModel, ModelConfig, get_model, load_checkpoint, save_checkpoint
from ..models.losses import gan_discriminator_loss
from ..progress import NoProgress, Progress
from .augment import augment_images
from .config import StageConfig, TrainConfig
from .distributed import Ranks, setup, teardown
from .finetune import init_from_checkpoint
from .history import epoch_means, plot_history
from .netvlad_init import describe_all_samples, init_netvlad_clusters
from .sampler import TupleSampler, hard_negative_candidates
from .steps import DistillStep, JointStep, TransferStep
from .tuples import TrainingSamples, cache_key, load_training_samples
from .validate import sample_recall, validation_summary
from .worlds import gather_samples

logger = logging.getLogger(__name__)

STATE_FORMAT = "i3dslam-train-state"
STAGES = ("transfer", "descriptor", "image")


def state_path(out_ckpt: Path) -> Path:
    return out_ckpt.with_name(out_ckpt.name + ".state")


def samples_cache_path(out_ckpt: Path, dataset: Dataset) -> Path:
    """The training-sample cache: next to the checkpoint, one per dataset."""
    return out_ckpt.parent / f"samples_{dataset.root.resolve().name}.npz"


def fit_model_config(config: ModelConfig, n_conditions: int) -> ModelConfig:
    """``config`` with the condition classifier sized to the dataset's train conditions."""
    if config.transfer.n_conditions == n_conditions:
        return config
    transfer = config.transfer.model_copy(update={"n_conditions": n_conditions})
    return ModelConfig.model_validate({**config.model_dump(), "transfer": transfer.model_dump()})


@dataclass
class RunState:
    """Everything a resumed run needs besides the config and the data."""

    epochs_done: dict[str, int] = field(default_factory=lambda: dict.fromkeys(STAGES, 0))
    history: list[dict] = field(default_factory=list)
    train_seconds: float = 0.0


class Trainer:
    """Holds model, optimizers and random generators of one run; one method per epoch kind.

    Under torchrun (``ranks``) each rank holds the same model; the step modules
    (``steps.py``) and D_beta are wrapped in DistributedDataParallel when a stage starts.
    """

    def __init__(
        self,
        config: TrainConfig,
        samples: TrainingSamples,
        device: torch.device,
        ranks: Ranks | None = None,
        init_ckpt: Path | None = None,
    ):
        self.config, self.device = config, device
        # smaller model inputs: pooled from the stored samples
        self.samples = samples.at_input_size(config.model.height, config.model.image_size[0])
        self.ranks = ranks or Ranks()
        self.model_config = fit_model_config(config.model, len(samples.condition_names))
        torch.manual_seed(config.seed)
        self.rng = self.ranks.rng(config.seed)
        self.model: DescriptorModel = get_model(self.model_config, device)
        if init_ckpt is not None:
            init_from_checkpoint(self.model, self.model_config, init_ckpt, config.init_parts)
        self.initialized = init_ckpt is not None  # NetVLAD keeps the checkpoint's clusters
        self.model.train()
        has_t = self.model.has_transfer
        t, d = config.transfer_stage, config.descriptor_stage
        gen = self.model.generator_parameters() if has_t else list(self.model.parameters())
        self.optimizers = {
            "descriptor": torch.optim.Adam(gen, lr=d.lr, weight_decay=d.weight_decay),
        }
        if has_t:
            self.optimizers["transfer"] = torch.optim.Adam(
                self.model.transfer.generator_parameters(), lr=t.lr, weight_decay=t.weight_decay
            )
            i = config.image_stage
            image_params = self.model.transfer.image_to_range_parameters()
            self.optimizers["image"] = torch.optim.Adam(
                image_params, lr=i.lr, weight_decay=i.weight_decay
            )
            # One discriminator optimizer for both stages (stage 2 keeps L_GAN in L_Transfer).
            self.optimizers["discriminator"] = torch.optim.Adam(
                self.model.discriminator_parameters(), lr=t.lr_discriminator, betas=(0.5, 0.999)
            )
        tc, dc = config.tuples, config.data
        n_neg = 0 if tc.negatives == "in_batch" else tc.n_neg
        self.sampler = TupleSampler(samples, dc.d_pos_m, dc.d_neg_m, tc.n_rot, tc.n_pos, n_neg)
        self.steps = {
            "transfer": TransferStep(self.model, config.loss),
            "descriptor": JointStep(self.model, config.loss, tc.n_neg),
            "image": DistillStep(
                self.model, config.image_stage.temperature, config.image_stage.weight_range_l1
            ),
        }
        self._wrapped: dict[str, torch.nn.Module] = {}
        self._range_bank: torch.Tensor | None = None  # stage 3's all_samples targets

    def wrapped(self, name: str) -> torch.nn.Module:
        """The step module (or D_beta) ``name``, DDP-wrapped at first use when distributed."""
        if name not in self._wrapped:
            if name == "discriminator":
                self._wrapped[name] = self.ranks.wrap(self.model.transfer.discriminator)
            else:
                step = self.steps[name]
                ignore = [n for n, _ in step.named_parameters() if ".discriminator." in n]
                self._wrapped[name] = self.ranks.wrap(step, ignore)
        return self._wrapped[name]

    def set_learning_rates(self, stage: str, stage_cfg: StageConfig, epoch: int) -> None:
        for group in self.optimizers[stage].param_groups:
            group["lr"] = stage_cfg.lr_at(stage_cfg.lr, epoch)
        if "discriminator" in self.optimizers and stage == "transfer":
            for group in self.optimizers["discriminator"].param_groups:
                group["lr"] = stage_cfg.lr_at(stage_cfg.lr_discriminator, epoch)

    # ------------------------------------------------------------------ batches

    def image_batch(self, sample: np.ndarray, rotation: np.ndarray) -> torch.Tensor:
        """Images ``[N x 3 x H x W]`` of samples at rotations (index arrays, flattened),
        augmented when the config says so, on the training device."""
        sample, rotation = sample.reshape(-1), rotation.reshape(-1)
        x = self.samples.image_batch(sample, rotation)
        if self.config.augment.enabled:
            y = self.samples.range_batch(sample, rotation)
            scale = self.config.model.range_scale_m
            x = augment_images(x, y, self.config.augment, self.rng, scale)
        return torch.from_numpy(x).to(self.device)

    def range_batch(self, sample: np.ndarray, rotation: np.ndarray) -> torch.Tensor:
        """Normalized range projections ``[N x 1 x H x W]`` of samples at rotations."""
        y = self.samples.range_batch(sample.reshape(-1), rotation.reshape(-1))
        return torch.from_numpy(y).to(self.device)

    def _labels(self, sample: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(self.samples.condition[sample]).to(self.device)

    def _epoch_batches(self, pool: np.ndarray, stage: StageConfig) -> list[np.ndarray]:
        """This rank's batches: its share (1 / world size) of ``samples_per_epoch``."""
        n = stage.samples_per_epoch or len(pool)
        n = -(-n // self.ranks.world_size)
        order = np.concatenate([self.rng.permutation(pool) for _ in range(-(-n // len(pool)))])
        order = order[:n]
        return [order[i : i + stage.batch_size] for i in range(0, n, stage.batch_size)]

    def _discriminator_step(self, y: torch.Tensor, y_hat: torch.Tensor) -> float:
        opt = self.optimizers["discriminator"]
        opt.zero_grad(set_to_none=True)
        logits = self.wrapped("discriminator")(torch.cat([y, y_hat]))  # one pass: one DDP sync
        real, fake = torch.split(logits, [len(y), len(y_hat)])
        loss = gan_discriminator_loss(real, fake, self.config.loss.gan_kind)
        loss.backward()
        opt.step()
        return float(loss.detach())

    def _step(self, stage: str, *inputs) -> tuple[dict[str, float], torch.Tensor | None]:
        """One generator step of ``stage``: forward + loss (wrapped), backward, update."""
        opt = self.optimizers[stage]
        total, terms, range_pred = self.wrapped(stage)(*inputs)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()
        return {k: float(v) for k, v in terms.items()} | {
            "total": float(total.detach())
        }, range_pred

    # ------------------------------------------------------------------ stage 1

    def transfer_epoch(self, advance) -> list[dict[str, float]]:
        """L_Transfer on paired images and projections at random rotations."""
        steps = []
        for batch in self._epoch_batches(np.arange(len(self.samples)), self.config.transfer_stage):
            rot = self.rng.integers(0, self.samples.n_rotations, len(batch))
            x, y = self.image_batch(batch, rot), self.range_batch(batch, rot)
            step, range_pred = self._step("transfer", x, y, self._labels(batch))
            if self.config.loss.uses_gan:
                step["discriminator"] = self._discriminator_step(y, range_pred)
            steps.append(step)
            advance(len(batch) * self.ranks.world_size)
        return steps

    # ------------------------------------------------------------------ stage 2

    def mine_hard_negatives(self) -> None:
        desc_image, desc_range = describe_all_samples(self.model, self.samples, self.device)
        pool = self.config.tuples.hard_pool
        self.sampler.set_hard_negatives(
            hard_negative_candidates(self.sampler, desc_image, desc_range, pool)
        )

    def _in_batch_anchors(self, anchors: np.ndarray) -> np.ndarray:
        """The second half of a batch replaced by hard negatives of the first half (those
        that can be anchors), so that in-batch negatives include mined ones."""
        hard = self.sampler.hard_negatives
        if hard is None:
            return anchors
        anchors = anchors.copy()
        half = (len(anchors) + 1) // 2
        for k, a in enumerate(anchors[: len(anchors) - half]):
            ok = hard[a][np.isin(hard[a], self.sampler.anchors)]
            if len(ok):
                anchors[half + k] = self.rng.choice(ok)
        return anchors

    def descriptor_epoch(self, advance) -> list[dict[str, float]]:
        """L_Joint on tuples S = [S_a, {S_rot}, {S_pos}, {S_neg}] in both domains."""
        steps, in_batch = [], self.config.tuples.negatives == "in_batch"
        for anchors in self._epoch_batches(self.sampler.anchors, self.config.descriptor_stage):
            if in_batch:
                anchors = self._in_batch_anchors(anchors)
            t = self.sampler.sample(anchors, self.rng)
            B = len(anchors)
            R, P, N = (p[0].shape[1] for p in (t.rotated, t.positives, t.negatives))
            parts = (t.anchor, t.rotated, t.positives, t.negatives)
            sample = np.concatenate([p[0].reshape(-1) for p in parts])
            rotation = np.concatenate([p[1].reshape(-1) for p in parts])
            x, y = self.image_batch(sample, rotation), self.range_batch(sample, rotation)
            mask = noise = None
            if in_batch:  # candidates: the batch's anchors, then its positives
                cand = np.concatenate([anchors, t.positives[0].reshape(-1)])
                allowed = self.sampler.is_negative(anchors[:, None], cand[None, :])
                mask = torch.from_numpy(allowed).to(self.device)
                noise = torch.from_numpy(self.rng.uniform(size=allowed.shape)).to(self.device)
            step, range_pred = self._step(
                "descriptor", x, y, self._labels(anchors), (B, R, P, N), mask, noise
            )
            if range_pred is not None and self.config.loss.uses_gan:
                step["discriminator"] = self._discriminator_step(y[:B], range_pred)
            steps.append(step)
            advance(len(anchors) * self.ranks.world_size)
        return steps

    # ------------------------------------------------------------------ stage 3

    def image_epoch(self, advance) -> list[dict[str, float]]:
        """The image branch onto the frozen range head: each image's descriptor must pick
        its own projection's out of the batch's (samples of one world closer than
        ``d_neg_m`` are no negatives) or, with ``negatives: all_samples``, out of every
        sample's (same-world samples closer than ``d_pos_m`` are no negatives)."""
        for p in self.model.head.parameters():
            p.requires_grad_(False)  # before the DDP wrap: the head gets no gradients
        steps, samples, cfg = [], self.samples, self.config
        bank = self.range_bank() if cfg.image_stage.negatives == "all_samples" else None
        xyz, world = samples.positions_xyz, samples.world_index
        for batch in self._epoch_batches(np.arange(len(samples)), cfg.image_stage):
            rot = self.rng.integers(0, samples.n_rotations, len(batch))
            x, y = self.image_batch(batch, rot), self.range_batch(batch, rot)
            if bank is None:
                others, radius_m = batch, cfg.data.d_neg_m
            else:
                others, radius_m = np.arange(len(samples)), cfg.data.d_pos_m
            near = np.linalg.norm(xyz[batch, None] - xyz[None, others], axis=2) < radius_m
            excluded = near & (world[batch, None] == world[None, others])
            excluded &= batch[:, None] != others[None]
            inputs = [x, y, torch.from_numpy(excluded).to(self.device)]
            if bank is not None:
                inputs += [bank, torch.from_numpy(batch).to(self.device)]
            step, _ = self._step("image", *inputs)
            steps.append(step)
            advance(len(batch) * self.ranks.world_size)
        return steps

    @torch.no_grad()
    def range_bank(self, batch_size: int = 256) -> torch.Tensor:
        """The frozen head's descriptors ``[N x D]`` of every sample's projection at
        rotation 0 (as a map database holds them), computed once per run."""
        if self._range_bank is None:
            rows = np.arange(len(self.samples))
            chunks = [rows[i : i + batch_size] for i in range(0, len(rows), batch_size)]
            self._range_bank = torch.cat(
                [self.model.head(self.range_batch(c, np.zeros_like(c))) for c in chunks]
            )
        return self._range_bank

    # ------------------------------------------------------------------ state

    def state_dict(self, run: RunState, config_json: str) -> dict:
        return {
            "format": STATE_FORMAT,
            "config_json": config_json,
            "model": self.model.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "numpy_rng": json.dumps(self.rng.bit_generator.state),
            "torch_rng": torch.get_rng_state(),
            "epochs_done": dict(run.epochs_done),
            "history": json.dumps(run.history),
            "train_seconds": run.train_seconds,
        }

    def load_state_dict(self, state: dict) -> RunState:
        self.model.load_state_dict(state["model"])
        for k, o in self.optimizers.items():
            if k in state["optimizers"]:
                o.load_state_dict(state["optimizers"][k])
        run = RunState(
            dict.fromkeys(STAGES, 0) | dict(state["epochs_done"]),
            json.loads(state["history"]),
            float(state["train_seconds"]),
        )
        if self.ranks.rank == 0:
            self.rng.bit_generator.state = json.loads(state["numpy_rng"])
        else:  # the state holds rank 0's generator: the others start a fresh stream
            self.rng = np.random.default_rng(
                [self.config.seed, self.ranks.rank, sum(run.epochs_done.values())]
            )
        torch.set_rng_state(state["torch_rng"])
        return run


def _save_state(path: Path, state: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def _load_state(path: Path, config_json: str) -> dict | None:
    if not path.is_file():
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds on a bad file
        raise ConfigError(
            f"{path}: unreadable training state ({type(exc).__name__}); delete it to start over"
        ) from None
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise ConfigError(f"{path}: not an i3dslam training state; delete it to start over")
    if state["config_json"] != config_json:
        raise ConfigError(
            f"{path}: made with a different training config or dataset; "
            "delete it or train without resuming"
        )
    return state


def best_path(out_ckpt: Path) -> Path:
    """Where the best validation epoch's weights are kept during a run."""
    return out_ckpt.with_name(out_ckpt.stem + "_best.pt")


def _validate_epoch(trainer: Trainer, val: TrainingSamples, run: RunState, out_ckpt: Path):
    """Recall on the validation worlds into the last history entry; the weights to
    ``best_path`` when its score is the best so far (ties: the later epoch)."""
    summary = validation_summary(sample_recall(trainer.model, val))
    scores = [h["val"]["score"] for h in run.history[:-1] if "val" in h]
    run.history[-1]["val"] = summary
    logger.info("validation recall@1 (5 m): %s", {k: round(v, 3) for k, v in summary.items()})
    if not scores or summary["score"] >= max(scores):
        epoch = run.history[-1]["epoch"]
        extra = {"best_epoch": epoch, "val": summary}
        save_checkpoint(best_path(out_ckpt), trainer.model, trainer.model_config, extra)


def _file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def train(
    data: Path | list[Path],
    config: TrainConfig,
    out_ckpt: Path,
    progress: Progress | None = None,
    resume: bool = True,
    init_ckpt: Path | None = None,
    val_data: list[Path] | None = None,
) -> Path:
    """Train ``config.model`` on ``data``; write ``out_ckpt``.

    Args:
        data: a dataset folder (its train traversals), a world ``.npz``, a folder of them,
            or a list of these (concatenated, one ``world_index`` each: ``worlds.py``).
        init_ckpt: start from this checkpoint's weights (same model config): fine-tuning.
        val_data: held-out world files / dataset folders: after each descriptor epoch the
            sample recall on them (``validate.py``) joins the history, and ``out_ckpt``
            gets the weights of the best epoch (``<stem>_best.pt`` holds them meanwhile).

    Also writes, next to it: ``<out_ckpt>.state`` (resumable run state),
    ``<stem>_config.yaml`` (the resolved config), ``<stem>_loss.png`` (loss curves) and
    the training-sample cache ``samples_<dataset>.npz`` of each dataset folder. Under
    torchrun (``distributed.py``) rank 0 alone writes them. Returns ``out_ckpt``.
    """
    out_ckpt = Path(out_ckpt)
    sources = [Path(d) for d in (data if isinstance(data, (list, tuple)) else [data])]
    torch.set_num_threads(config.threads)
    from ..models.factory import resolve_device

    ranks, device_name = setup(config.device)
    progress = (progress or NoProgress()) if ranks.is_main else NoProgress()
    device = resolve_device(device_name)
    if config.model.height != config.model.width:
        raise ConfigError(
            f"model inputs are square, got {config.model.height}x{config.model.width}"
        )

    def load_dataset(root: Path) -> tuple[TrainingSamples, str]:
        dataset = Dataset.open(root)
        size = config.model.image_size[0]  # ranges are pooled from there (at_input_size)
        key = cache_key(dataset, config.data, size)
        cache = samples_cache_path(out_ckpt, dataset)
        return load_training_samples(dataset, config.data, cache, size, progress), key

    if not ranks.is_main:
        ranks.barrier()  # rank 0 builds the sample caches first
    samples, samples_key, world_meta = gather_samples(sources, load_dataset)
    if ranks.is_main:
        ranks.barrier()
    trainer = Trainer(config, samples, device, ranks, init_ckpt)
    val_samples = None
    if val_data and ranks.is_main:
        val_samples = gather_samples([Path(v) for v in val_data], load_dataset)[0]
    # The state belongs to this config and these training samples (wherever the dataset lives).
    identity = config.model_dump(mode="json", exclude={"device", "threads", "checkpoint_every"})
    init_key = None if init_ckpt is None else _file_digest(init_ckpt)
    config_json = json.dumps(
        [identity, samples_key] + ([init_key] if init_key else []), sort_keys=True
    )
    state_file = state_path(out_ckpt)
    state = _load_state(state_file, config_json) if resume else None
    run = trainer.load_state_dict(state) if state is not None else RunState()
    if state is not None and ranks.is_main:
        logger.info("resuming from %s (epochs done: %s)", state_file, run.epochs_done)
    if ranks.is_main:
        save_config(config, out_ckpt.with_name(out_ckpt.stem + "_config.yaml"))

    stage_cfgs = {
        "transfer": config.transfer_stage,
        "descriptor": config.descriptor_stage,
        "image": config.image_stage,
    }
    epochs = {s: c.epochs for s, c in stage_cfgs.items()}
    epoch_fns = {
        "transfer": trainer.transfer_epoch,
        "descriptor": trainer.descriptor_epoch,
        "image": trainer.image_epoch,
    }
    if not trainer.model.has_transfer:
        epochs["transfer"] = epochs["image"] = 0
    for stage in STAGES:
        stage_cfg = stage_cfgs[stage]
        for epoch in range(run.epochs_done[stage], epochs[stage]):
            t0 = time.perf_counter()
            trainer.set_learning_rates(stage, stage_cfg, epoch)
            pool = len(samples)
            if stage == "descriptor":
                if epoch == 0 and not trainer.initialized:
                    init_netvlad_clusters(trainer.model, trainer.samples, device, config.seed)
                elif config.tuples.mining == "hard" and (
                    trainer.sampler.hard_negatives is None
                    or (epoch - 1) % config.tuples.mine_every == 0
                ):
                    trainer.mine_hard_negatives()
                pool = len(trainer.sampler.anchors)
            n = stage_cfg.samples_per_epoch or pool
            advance = progress.task(f"{stage} epoch {epoch + 1}/{epochs[stage]}", n)
            steps = epoch_fns[stage](advance)
            run.train_seconds += time.perf_counter() - t0
            run.history.append({"stage": stage, "epoch": epoch, "losses": epoch_means(steps)})
            run.epochs_done[stage] = epoch + 1
            last = epoch + 1 == epochs[stage]
            if val_samples is not None and stage != "transfer":
                _validate_epoch(trainer, val_samples, run, out_ckpt)
            if ranks.is_main:
                logger.info("%s epoch %d: %s", stage, epoch + 1, run.history[-1]["losses"])
                if last or (epoch + 1) % config.checkpoint_every == 0:
                    _save_state(state_file, trainer.state_dict(run, config_json))

    if ranks.is_main:
        plot_history(run.history, out_ckpt.with_name(out_ckpt.stem + "_loss.png"))
        extra = {
            "loss_config": config.loss.model_dump(mode="json"),
            "condition_names": list(samples.condition_names),
            "train_config_json": config.model_dump_json(),
            "dataset": ", ".join(_portable_path(s) for s in sources),
            "worlds": json.dumps(world_meta),
            "init_ckpt": "" if init_ckpt is None else _portable_path(init_ckpt),
            "world_size": ranks.world_size,
            "train_sequences": list(samples.sequence_names),
            "n_samples": len(samples),
            "epochs": dict(run.epochs_done),
            "train_seconds": round(run.train_seconds, 1),
            "history": run.history,
        }
        if val_samples is not None and best_path(out_ckpt).is_file():
            best, _, best_extra = load_checkpoint(best_path(out_ckpt))
            trainer.model.load_state_dict(best.state_dict())
            extra |= {"best_epoch": best_extra["best_epoch"], "val": best_extra["val"]}
        save_checkpoint(out_ckpt, trainer.model.eval(), trainer.model_config, extra)
        logger.info("checkpoint written to %s (%.0f s of training)", out_ckpt, run.train_seconds)
    teardown(ranks)
    return out_ckpt


def _portable_path(path: str | Path) -> str:
    """``path`` as the checkpoint records it: relative to the working folder when inside it,
    else its last two parts (a shipped checkpoint carries no machine's absolute paths)."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(Path(*path.parts[-2:]))
