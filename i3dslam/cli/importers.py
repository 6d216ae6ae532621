"""Recording commands: ``import rosbag``, ``import video``, ``export rosbag``, ``map import``."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import RichProgress, app, console, handle_errors, progress_bar
from .models import map_app

import_app = typer.Typer(no_args_is_help=True, help="Import real recordings into a dataset.")
export_app = typer.Typer(no_args_is_help=True, help="Export dataset sequences.")
app.add_typer(import_app, name="import")
app.add_typer(export_app, name="export")


def _print_sequence(seq_dir: Path) -> None:
    from ..dataset import Sequence

    seq = Sequence.open(seq_dir)
    cam = seq.meta.camera
    gt = "with" if seq.poses_gt is not None else "without"
    console.print(
        f"{len(seq)} frames {cam.width}x{cam.height} at {cam.rate_hz:.2f} Hz, "
        f"{gt} ground truth -> [bold]{seq_dir}[/bold]"
    )


@import_app.command("rosbag")
@handle_errors
def import_rosbag(
    bags: list[Path] = typer.Argument(..., help="ROS 1 .bag files or ROS 2 bag folders"),
    image_topic: str = typer.Option(..., help="sensor_msgs/Image or CompressedImage topic"),
    lidar_topic: str = typer.Option(None, help="sensor_msgs/PointCloud2 topic -> scans/"),
    pose_topic: str = typer.Option(
        None, help="PoseStamped / Odometry / TFMessage topic -> poses_gt.tum"
    ),
    tf_frame: str = typer.Option(None, help="child frame of the poses when --pose-topic is /tf"),
    start: float = typer.Option(None, help="seconds after the bag's start"),
    duration: float = typer.Option(None, help="seconds to import"),
    out: Path = typer.Option(..., help="dataset folder to write into (created if needed)"),
    name: str = typer.Option(None, help="sequence name (default: the first bag's name)"),
    overwrite: bool = typer.Option(False, help="replace a sequence of the same name"),
):
    """Import one traversal from ROS bags: 360-degree images, LiDAR scans, poses."""
    from ..io.rosbag import import_rosbag as run_import

    with progress_bar() as bar:
        seq_dir = run_import(
            bags,
            out,
            image_topic,
            lidar_topic,
            pose_topic,
            start,
            duration,
            name,
            overwrite,
            RichProgress(bar),
            tf_frame,
        )
    _print_sequence(seq_dir)


@import_app.command("video")
@handle_errors
def import_video(
    video: Path = typer.Argument(..., help="equirectangular 360-degree video (MP4, ...)"),
    timestamps: Path = typer.Option(None, help="frame times, one per video frame (seconds)"),
    every: int = typer.Option(1, min=1, help="keep every N-th frame"),
    out: Path = typer.Option(..., help="dataset folder to write into (created if needed)"),
    name: str = typer.Option(None, help="sequence name (default: the video's name)"),
    overwrite: bool = typer.Option(False, help="replace a sequence of the same name"),
):
    """Import a 360-degree video as one traversal (frame times from the container)."""
    from ..io.video import import_video as run_import

    with progress_bar() as bar:
        seq_dir = run_import(video, out, name, timestamps, every, overwrite, RichProgress(bar))
    _print_sequence(seq_dir)


@export_app.command("rosbag")
@handle_errors
def export_rosbag(
    dataset: Path = typer.Argument(..., help="dataset folder"),
    sequence: str = typer.Argument(..., help="sequence name"),
    out: Path = typer.Option(..., help="bag to write (.bag file for ROS 1, folder for ROS 2)"),
    ros2: bool = typer.Option(False, "--ros2/--ros1", help="ROS 2 bag instead of ROS 1"),
    mcap: bool = typer.Option(False, help="ROS 2 bag in mcap storage instead of sqlite3"),
):
    """Write a sequence as a ROS bag: CompressedImage, PoseStamped, PointCloud2."""
    from ..dataset import Sequence
    from ..io.rosbag_export import export_rosbag as run_export

    seq = Sequence.open(dataset / "sequences" / sequence)
    with progress_bar() as bar:
        path = run_export(
            seq, out, 2 if ros2 or mcap else 1, "mcap" if mcap else "sqlite3", RichProgress(bar)
        )
    console.print(f"{len(seq)} frames written to [bold]{path}[/bold]")


@map_app.command("import")
@handle_errors
def map_import(
    map_file: Path = typer.Argument(
        ..., help="point cloud: .pcd .ply .las .laz .e57 .xyz .txt .csv .asc"
    ),
    transform: Path = typer.Option(None, help="4x4 T_world_map text file applied to every point"),
    voxel: float = typer.Option(0.1, min=1e-4, help="voxel size of the stored map (m)"),
    poses: Path = typer.Option(None, help="TUM trajectory through the map (map keyframes)"),
    out: Path = typer.Option(..., help="dataset folder to write map/ into"),
):
    """Import a LiDAR map (voxelized in chunks) as DATASET/map/map.pcd."""
    from ..io.pointcloud import import_map

    with progress_bar() as bar:
        path = import_map(map_file, out, voxel, transform, poses, progress=RichProgress(bar))
    console.print(f"map written to [bold]{path}[/bold]")
    if poses is None and not (path.parent / "lidar_poses.tum").is_file():
        console.print(
            "no --poses: `map build` places its keyframes on the map's walkable ground; give"
            " the survey's trajectory with --poses to render them along it instead"
        )


@map_app.command("from-scans")
@handle_errors
def map_from_scans(
    bag: list[Path] = typer.Option(None, help="ROS bag(s) with a PointCloud2 topic"),
    lidar_topic: str = typer.Option(None, help="PointCloud2 topic of --bag"),
    scans: Path = typer.Option(None, help="a scans/ folder (e.g. DATASET/sequences/S/scans)"),
    voxel: float = typer.Option(0.1, min=1e-3, help="voxel size of the stored map (m)"),
    max_range: float = typer.Option(100.0, min=1.0, help="LiDAR points beyond are ignored (m)"),
    ground: bool = typer.Option(
        True, "--ground/--no-ground", help="keep each scan's ground plane out of kiss-icp"
    ),
    loops: bool = typer.Option(
        True, "--loops/--no-loops", help="loop closures where the route revisits a place"
    ),
    refine_rounds: int = typer.Option(
        None, min=0, help="rounds of each scan registered again against the previous ones"
    ),
    out: Path = typer.Option(..., help="dataset folder to write map/ into"),
):
    """LiDAR odometry (kiss-icp) over scans -> DATASET/map/map.pcd + map/lidar_poses.tum."""
    from ..io.lidar_odometry import LidarOdometryConfig
    from ..io.lidar_odometry import map_from_scans as run_map

    if (scans is None) == (not bag):
        raise typer.BadParameter("give either --bag with --lidar-topic, or --scans")
    if bag:
        if lidar_topic is None:
            raise typer.BadParameter("--bag needs --lidar-topic")
        from ..io.rosbag import bag_scans

        n, stream = bag_scans(bag, lidar_topic)
    else:
        from ..io.scans import ScanFolder, folder_scans

        folder = ScanFolder.open(scans)
        n, stream = len(folder), folder_scans(folder)
    config = LidarOdometryConfig(
        map_voxel_m=voxel,
        max_range_m=max_range,
        **({} if ground else {"ground": None}),
        **({} if loops else {"loops": None}),
        **({} if refine_rounds is None else {"refine_rounds": refine_rounds}),
    )
    with progress_bar() as bar:
        path = run_map(stream, n, out, config, RichProgress(bar))
    console.print(f"map written to [bold]{path}[/bold]")


gt_app = typer.Typer(no_args_is_help=True, help="Ground truth from other sensors.")
app.add_typer(gt_app, name="gt")


@gt_app.command("from-lidar")
@handle_errors
def gt_from_lidar(
    dataset: Path = typer.Argument(..., help="dataset folder with map/map.pcd"),
    sequence: str = typer.Argument(..., help="sequence name"),
    scans: Path = typer.Option(None, help="the traversal's scans/ folder (default SEQ/scans)"),
    extrinsic: Path = typer.Option(..., help="4x4 T_cam_lidar text file"),
    initial_pose: Path = typer.Option(..., help="4x4 T_world_lidar of the first scan (~1 m)"),
):
    """Register the traversal's LiDAR scans to the map -> SEQ/poses_gt.tum of the camera."""
    from ..dataset import Sequence
    from ..io.lidar_gt import gt_from_lidar as run_gt
    from ..io.pointcloud import read_transform
    from ..io.scans import SCAN_DIR, ScanFolder, folder_scans
    from ..map_io import read_map_pcd

    seq = Sequence.open(dataset / "sequences" / sequence)
    folder = ScanFolder.open(scans or seq.root / SCAN_DIR)
    map_points = read_map_pcd(dataset / "map" / "map.pcd")
    with progress_bar() as bar:
        traj = run_gt(
            seq,
            folder_scans(folder),
            map_points,
            read_transform(extrinsic),
            read_transform(initial_pose),
            progress=RichProgress(bar),
        )
    console.print(
        f"{len(traj)} camera poses ({traj.path_length_m():.1f} m) -> "
        f"[bold]{seq.root / 'poses_gt.tum'}[/bold]"
    )
