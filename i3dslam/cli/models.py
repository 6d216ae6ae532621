"""Model commands: ``train``, ``map build``, ``recall``.

``--ckpt`` defaults to the shipped checkpoint of ``--method`` (default i3dloc):
``i3dslam/checkpoints/<method>_small.pt``, trained on the simulated campus ``small`` preset.
"""

from __future__ import annotations

from pathlib import Path

import typer

from ..config import config_from_options
from ..errors import ConfigError
from ..loc.config import RerankConfig
from ..loc.map_keyframes import GridKeyframeConfig
from .common import RichProgress, app, console, handle_errors, progress_bar

# The same names as i3dslam.models.checkpoint.SHIPPED_METHODS (not imported: keeps torch
# out of CLI start-up).
SHIPPED_METHODS = ("i3dloc", "netvlad", "twobranch", "i3dnet")

_RERANK_DEFAULT = RerankConfig()  # the CLI's defaults are the config's
_GRID_DEFAULT = GridKeyframeConfig()
_KEYFRAMES_HELP = "map keyframes: along map/lidar_poses.tum, on a grid over the map's ground, "
_KEYFRAMES_HELP += "or auto (the trajectory when there is one)"

map_app = typer.Typer(no_args_is_help=True, help="Map database commands.")
app.add_typer(map_app, name="map")


def _load_model(ckpt: Path | None, method: str | None, device: str):
    """The model of ``ckpt`` (or of the shipped checkpoint of ``method``), checked to be
    ``method`` when both are given. Returns ``(model, config, path)``."""
    import torch

    from ..models import load_checkpoint
    from ..models.checkpoint import shipped_checkpoint

    torch.set_num_threads(1)  # batch inference: one thread is fastest on a busy 2-core host
    path = ckpt if ckpt is not None else shipped_checkpoint(method or "i3dloc")
    model, config, _ = load_checkpoint(path, device)
    if method is not None and config.name != method:
        raise ConfigError(f"{path}: is a '{config.name}' model, not '{method}'")
    return model, config, path


@app.command()
@handle_errors
def train(
    data: list[Path] = typer.Option(
        ...,
        help="dataset folder (its train traversals), world .npz file or folder of them; "
        "repeat for several (one world each)",
    ),
    config: str = typer.Option(..., help="train preset name (configs/train/) or a YAML path"),
    out: Path = typer.Option(..., help="checkpoint to write (.pt); run files go next to it"),
    device: str = typer.Option(None, help="cpu or cuda (default: the config's)"),
    resume: bool = typer.Option(True, help="continue from <out>.state when it exists"),
    init: Path = typer.Option(
        None, help="start from this checkpoint's weights (fine-tuning; same model config)"
    ),
    val_data: list[Path] = typer.Option(
        None, help="held-out world files / folders: recall per epoch, keep the best epoch"
    ),
):
    """Train a descriptor model (stage 1 transfer, stage 2 descriptors), resumably; runs
    unchanged under ``torchrun --nproc-per-node N`` (DistributedDataParallel)."""
    from ..run_folder import check_output_file
    from ..train import load_train_config
    from ..train import train as train_model

    check_output_file(out)
    cfg = load_train_config(config)
    if device is not None:
        cfg = cfg.model_copy(update={"device": device})
    with progress_bar() as bar:
        path = train_model(
            data,
            cfg,
            out,
            progress=RichProgress(bar),
            resume=resume,
            init_ckpt=init,
            val_data=val_data or None,
        )
    console.print(f"checkpoint written to [bold]{path}[/bold]")


@map_app.command("build")
@handle_errors
def map_build(
    data: Path = typer.Option(..., help="dataset folder (its map is described)"),
    out: Path = typer.Option(..., help="map database to write (.npz)"),
    ckpt: Path = typer.Option(None, help="model checkpoint (default: the shipped one)"),
    method: str = typer.Option(None, help=f"shipped model to use: {', '.join(SHIPPED_METHODS)}"),
    spacing: float = typer.Option(1.0, help="keyframe spacing along the trajectory / grid (m)"),
    height_offset: float = typer.Option(
        None,
        help="trajectory keyframes this far above the mapping LiDAR (m); default: the train "
        "traversals' cameras' median height above it",
    ),
    keyframes: str = typer.Option("auto", help=_KEYFRAMES_HELP),
    camera_height: float = typer.Option(
        _GRID_DEFAULT.camera_height_m, help="grid keyframes this far above the ground (m)"
    ),
    max_from_ground: float = typer.Option(
        None, "--max-from-ground-m", help="grid: only ground this far above the lowest (m)"
    ),
    max_keyframes: int = typer.Option(
        _GRID_DEFAULT.max_keyframes, help="grid: refuse more keyframes than this"
    ),
    device: str = typer.Option("cpu", help="cpu or cuda"),
):
    """Describe the map's range projections at keyframes; write a searchable database."""
    from ..dataset import Dataset
    from ..loc.database import checkpoint_fingerprint
    from ..loc.map_build import build_map_database, check_build_options
    from ..run_folder import check_output_file, output_file

    check_output_file(out)
    check_build_options(spacing, height_offset, keyframes)
    flags = {
        "spacing_m": "--spacing",
        "camera_height_m": "--camera-height",
        "max_from_ground_m": "--max-from-ground-m",
        "max_keyframes": "--max-keyframes",
    }
    grid = config_from_options(
        GridKeyframeConfig,
        flags,
        spacing_m=spacing,
        camera_height_m=camera_height,
        max_from_ground_m=max_from_ground,
        max_keyframes=max_keyframes,
    )
    dataset = Dataset.open(data)
    model, config, path = _load_model(ckpt, method, device)
    with progress_bar() as bar:
        db = build_map_database(
            dataset,
            model,
            spacing,
            progress=RichProgress(bar),
            meta={
                "model_name": config.name,
                "ckpt": str(path),
                "ckpt_sha256": checkpoint_fingerprint(path),
            },
            height_offset_m=height_offset,
            keyframes=keyframes,
            grid=grid,
        )
    with output_file(out) as tmp_path:
        db.save(tmp_path)
    console.print(f"{len(db)} keyframes ({config.name}) written to [bold]{out}[/bold]")


@app.command()
@handle_errors
def recall(
    data: Path = typer.Option(..., help="dataset folder (its eval traversals are the queries)"),
    out: Path = typer.Option(..., help="folder for recall.json and recall.md"),
    ckpt: Path = typer.Option(None, help="model checkpoint (default: the shipped one)"),
    method: str = typer.Option(None, help=f"shipped model to use: {', '.join(SHIPPED_METHODS)}"),
    query_spacing: float = typer.Option(1.0, help="one query per this much walking (m)"),
    device: str = typer.Option("cpu", help="cpu or cuda"),
    keyframes: str = typer.Option("auto", help=_KEYFRAMES_HELP),
    rerank_k: int = typer.Option(
        _RERANK_DEFAULT.top_k,
        help="re-rank this many top candidates by range NCC (0: descriptor only, as the paper)",
    ),
    rerank_weight: float = typer.Option(
        _RERANK_DEFAULT.weight, help="re-ranking score: descriptor distance - this x NCC", min=0.0
    ),
):
    """Place-recognition recall@1 / recall@1% of camera frames against the map database."""
    from ..dataset import Dataset
    from ..loc.map_build import build_map_database, check_build_options
    from ..loc.recall_eval import evaluate_recall, recall_markdown
    from ..run_folder import check_output_folder

    flags = {"top_k": "--rerank-k", "weight": "--rerank-weight"}
    rerank = config_from_options(RerankConfig, flags, top_k=rerank_k, weight=rerank_weight)
    check_build_options(1.0, None, keyframes)
    check_output_folder(out, overwrite=True)  # recall.json / recall.md are replaced
    dataset = Dataset.open(data)
    model, config, path = _load_model(ckpt, method, device)
    with progress_bar() as bar:
        progress = RichProgress(bar)
        meta = {"model_name": config.name, "ckpt": str(path)}
        db = build_map_database(dataset, model, progress=progress, meta=meta, keyframes=keyframes)
        result = evaluate_recall(
            dataset,
            model,
            out,
            query_spacing,
            progress,
            database=db,
            method=method or config.name,
            rerank=rerank,
        )
    console.print(recall_markdown(result), highlight=False)
    console.print(f"written to [bold]{out}[/bold]")
