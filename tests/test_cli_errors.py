"""Every command against every class of bad input: exit 1, exactly one line on stderr, no
traceback, and the results of an earlier run at ``--out`` untouched (nothing left beside)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from helpers import R_YDOWN_ZUP, curvy_walk, odometry_of
from typer.testing import CliRunner

from i3dslam.backend import PriorSet, write_priors
from i3dslam.cli import app
from i3dslam.dataset import Dataset
from i3dslam.errors import ConfigError
from i3dslam.geometry import Trajectory, make_pose, write_tum
from i3dslam.loc.database import checkpoint_fingerprint
from i3dslam.loc.map_build import build_map_database, check_build_options
from i3dslam.models import get_model, save_checkpoint, tiny_model_config

runner = CliRunner(env={"COLUMNS": "80"})  # narrow: a long message must still be one line

FOLDER_COMMANDS = ("vo", "localize", "sim", "recall")
FILE_COMMANDS = ("fuse", "map build", "train")


@pytest.fixture(scope="module")
def inputs(tiny_campus, tmp_path_factory):
    """Valid inputs of every command, and broken variants of each kind of file."""
    root = tmp_path_factory.mktemp("inputs")
    torch.manual_seed(0)
    config = tiny_model_config()
    ckpt = save_checkpoint(root / "tiny.pt", get_model(config), config)
    save_checkpoint(root / "other.pt", get_model(config), config)
    db = build_map_database(
        Dataset.open(tiny_campus),
        get_model(config).eval(),
        spacing_m=4.0,
        meta={"ckpt": str(ckpt), "ckpt_sha256": checkpoint_fingerprint(ckpt)},
    )
    db.save(root / "db.npz")
    db.desc_db[3] = np.nan  # bypasses the constructor's check, as a foreign writer would
    np.savez(
        root / "nan_db.npz",
        desc_db=db.desc_db,
        T_world_key=db.T_world_key,
        meta=np.array(json.dumps({"format_version": 1})),
    )
    (root / "empty_db.npz").write_bytes(b"")
    payload = torch.load(ckpt, weights_only=True)
    torch.save({**payload, "dtype": "nn"}, root / "dtype.pt")
    torch.save({"evil": shutil.rmtree}, root / "evil.pt")
    (root / "latin1.yaml").write_bytes("# r\xe9glage\nmax_frames: 3\n".encode("latin-1"))
    (root / "broken.yaml").write_text("tracking: {min_inliers: 40\nquality: [\n")
    (root / "nan.yaml").write_text("tilt_sigma_deg: .nan\n")
    gt = curvy_walk(80)
    write_tum(root / "odom.tum", odometry_of(gt))
    y_down = make_pose(R_YDOWN_ZUP, np.zeros(3))
    for name, T_map_world in (("priors", np.eye(4)), ("priors_ydown", y_down)):
        g = Trajectory(gt.t_sec, T_map_world @ gt.T_world_cam)
        write_priors(
            root / f"{name}.txt",
            PriorSet(g.t_sec[::4], g.positions_xyz[::4], np.ones(len(g.t_sec[::4]))),
        )
    nan_rig = root / "nan_rig"
    shutil.copytree(tiny_campus, nan_rig)
    (nan_rig / "map" / "rig.yaml").write_text("camera_height_above_lidar_m: .nan\n")
    return {
        "ds": str(tiny_campus),
        "seq": str(tiny_campus / "sequences" / "eval_00_night"),
        "nan_rig": str(nan_rig),
        **{p.stem: str(p) for p in root.iterdir()},
    }


def command(name: str, i: dict, out: str, **opt) -> list[str]:
    """Valid arguments of ``name`` writing ``out``, with options replaced by ``opt``."""
    base = {
        "vo": ["vo", i["seq"], "--overwrite"],
        "localize": ["localize", i["seq"], "--db", i["db"], "--ckpt", i["tiny"], "--overwrite"],
        "sim": ["sim", "--world", "campus", "--preset", "tiny", "--overwrite"],
        "recall": ["recall", "--data", i["ds"], "--ckpt", i["tiny"]],
        "fuse": ["fuse", "--odometry", i["odom"], "--priors", i["priors"]],
        "map build": ["map", "build", "--data", i["ds"], "--ckpt", i["tiny"]],
        "train": ["train", "--data", i["ds"], "--config", "tiny"],
    }[name]
    args = [*base, "--out", out]
    if opt.pop("overwrite", True) is None:
        args.remove("--overwrite")
    for key, value in opt.items():
        flag = "--" + key.replace("_", "-")
        if flag in args:
            args[args.index(flag) + 1] = value
        else:
            args += [flag, value]
    return args


def bad_inputs():
    """``(id, command, options (values name keys of `inputs`), expected text)``."""
    config_flag = {
        "vo": "config",
        "localize": "config",
        "fuse": "config",
        "sim": "preset",
        "train": "config",
    }
    for name, flag in config_flag.items():
        yield f"{name}-latin1-yaml", name, {flag: "latin1"}, "not UTF-8 text"
        yield f"{name}-broken-yaml", name, {flag: "broken"}, "not valid YAML (line"
    yield "fuse-nan-sigma", "fuse", {"config": "nan"}, "tilt_sigma_deg: Input should be a finite"
    yield "recall-rerank-k", "recall", {"rerank_k": "-1"}, "--rerank-k: Input should be greater"
    for name in ("localize", "map build", "recall"):
        yield f"{name}-dtype-ckpt", name, {"ckpt": "dtype"}, "dtype 'nn' is not a torch dtype"
        yield f"{name}-evil-ckpt", name, {"ckpt": "evil"}, "refused by the safe loader"
    yield "localize-empty-db", "localize", {"db": "empty_db"}, "(empty file)"
    yield "localize-nan-db", "localize", {"db": "nan_db"}, "non-finite descriptors"
    yield "localize-other-ckpt", "localize", {"ckpt": "other"}, "--allow-other-ckpt"
    yield "map-build-spacing", "map build", {"spacing": "-1"}, "--spacing must be a positive"
    yield "map-build-height-nan", "map build", {"height_offset": "NaN"}, "--height-offset must"
    yield "map-build-rig-nan", "map build", {"data": "nan_rig"}, "Input should be a finite"
    yield "fuse-y-down-map", "fuse", {"priors": "priors_ydown"}, "not z-up"


def _snapshot(path) -> dict:
    if path.is_file():
        return {".": path.read_bytes()}
    return {str(p.relative_to(path)): p.read_bytes() for p in path.rglob("*") if p.is_file()}


def _earlier_results(out, name: str) -> None:
    if name in FILE_COMMANDS:
        out.write_text("earlier results\n")
    else:
        out.mkdir()
        (out / "fused.tum").write_text("earlier results\n")


def _assert_one_line_failure(args, expected: str, *untouched) -> str:
    before = [_snapshot(p) for p in untouched]
    listing = sorted(p.name for p in untouched[0].parent.iterdir())
    result = runner.invoke(app, args)
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert expected in lines[0] and "Traceback" not in result.output, lines[0]
    assert "weights_only" not in result.output  # never advise loading an unknown file unsafely
    assert [_snapshot(p) for p in untouched] == before
    assert sorted(p.name for p in untouched[0].parent.iterdir()) == listing  # nothing beside
    return lines[0]


@pytest.mark.parametrize("case", list(bad_inputs()), ids=lambda c: c[0])
def test_bad_input_is_one_line_and_leaves_earlier_results(case, inputs, tmp_path):
    _, name, options, expected = case
    out = tmp_path / ("prev.npz" if name in FILE_COMMANDS else "prev")
    _earlier_results(out, name)
    opt = {k: inputs.get(v, v) for k, v in options.items()}
    _assert_one_line_failure(command(name, inputs, str(out), **opt), expected, out)


@pytest.mark.parametrize("name", FOLDER_COMMANDS + FILE_COMMANDS)
def test_output_paths_are_checked_before_any_work(name, inputs, tmp_path):
    """``--out`` an existing file / folder of the wrong kind, or under a file; and a folder
    of earlier results without ``--overwrite``."""
    wrong = tmp_path / "wrong"
    if name in FILE_COMMANDS:
        wrong.mkdir()
        (wrong / "keep.txt").write_text("x")
        _assert_one_line_failure(command(name, inputs, str(wrong)), "is a folder", wrong)
    else:
        wrong.write_text("a file")
        _assert_one_line_failure(command(name, inputs, str(wrong)), "is a file", wrong)
    blocker = tmp_path / "blocker"
    blocker.write_text("a file")
    _assert_one_line_failure(
        command(name, inputs, str(blocker / "sub" / "out")), "is a file, not a folder", blocker
    )
    if name in ("vo", "localize", "sim"):
        prev = tmp_path / "prev"
        _earlier_results(prev, name)
        args = command(name, inputs, str(prev), overwrite=None)
        _assert_one_line_failure(args, "pass --overwrite", prev)


def test_build_options_are_checked_in_the_library_too():
    with pytest.raises(ConfigError, match="--height-offset must be a finite"):
        check_build_options(1.0, float("nan"))
    with pytest.raises(ConfigError, match="--spacing must be a positive"):
        check_build_options(float("inf"), None)
