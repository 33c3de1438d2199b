"""Reproduction: the transcribed paper tables, the snippet ATE, the report writers and an end-to-end smoke run."""

from __future__ import annotations

import json
import math
import shutil
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from plgin_train.config import DataConfig, load_config, load_yaml_chain
from plgin_train.eval.gt_export import load_gt_depths
from plgin_train.eval.pose import evaluate_pose, evaluate_pose_snippets, load_gt_poses, relative_poses
from plgin_train.eval.predict import model_relative_poses
from plgin_train.experiments.reproduce import (
    CONFIGS_DIR,
    Reproduction,
    evaluate_depth_row,
    evaluate_pose_row,
    format_results_markdown,
    load_paper_results,
    main,
    plot_figure1,
    row_kind,
    train_row,
    write_report,
)
from plgin_train.model import build_model

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
PAPER = load_paper_results()


def _resolution(row: str) -> str:
    data = load_yaml_chain(CONFIGS_DIR / f"{row}.yaml").get("data", {})
    return f"{data.get('width', DataConfig.width)}x{data.get('height', DataConfig.height)}"


def _wcl_entries(row: str) -> list[dict]:
    return [e for e in load_yaml_chain(CONFIGS_DIR / f"{row}.yaml").get("losses", []) if e["name"] == "wcl"]


@pytest.mark.parametrize("table", ["table1", "table2", "table3"])
def test_paper_rows_are_configs_of_this_project(table):
    """Every keyed row is a config under configs/ of the right kind (raw = depth, odom = pose) and resolution;
    WCL rows (and only they) have a wcl loss; baselines are rows of the same table."""
    rows = PAPER[table]["rows"]
    assert rows
    for row, entry in rows.items():
        assert (CONFIGS_DIR / f"{row}.yaml").is_file(), f"{table}: no config for {row}"
        assert row_kind(row) == ("pose" if table == "table2" else "depth"), row
        assert entry["resolution"] == _resolution(row), row
        assert bool(_wcl_entries(row)) == entry["wcl"], row
        if entry["wcl"]:
            assert entry["baseline"] in rows and not rows[entry["baseline"]]["wcl"], row


@pytest.mark.parametrize("table", ["table1", "table3"])
def test_depth_rows_have_the_seven_metrics(table):
    entries = list(PAPER[table]["rows"].values()) + list(PAPER[table].get("other_methods", []))
    for entry in entries:
        assert tuple(entry["metrics"]) == METRICS, entry["method"]
        assert all(isinstance(v, float) and 0 < v < 10 for v in entry["metrics"].values()), entry["method"]
        assert entry["metrics"]["a1"] <= entry["metrics"]["a2"] <= entry["metrics"]["a3"] < 1, entry["method"]
    assert PAPER["metric_names"] == list(METRICS)
    assert len(entries) == (20 if table == "table1" else 14)  # the paper's row counts


def test_pose_rows_have_ate_on_09_and_10():
    for entry in list(PAPER["table2"]["rows"].values()) + PAPER["table2"]["other_methods"]:
        assert sorted(entry["ate"]) == ["09", "10"]
        for value in entry["ate"].values():
            assert sorted(value) == ["mean", "std"] and 0 < value["mean"] < 1 and 0 < value["std"] < 1
    for row, entry in PAPER["table2"]["rows"].items():
        frame_ids = load_yaml_chain(CONFIGS_DIR / f"{row}.yaml")["data"]["frame_ids"]
        # Zhou et al. feed the whole 5-frame snippet; monodepth2 one pair at a time
        assert entry["frames"] == (len(frame_ids) if entry["frames"] == 5 else 2), row


def test_ablation_rows_match_their_configs():
    """Table 3's lambda_w, n_c and n_r are the weight and grid of the row config's wcl entry."""
    for row, entry in PAPER["table3"]["rows"].items():
        wcl = _wcl_entries(row)
        if entry["lambda"] is None:
            assert not wcl and entry["n_c"] is None and entry["n_r"] is None
        else:
            assert (wcl[0]["weight"], wcl[0]["n_c"], wcl[0]["n_r"]) == (entry["lambda"], entry["n_c"], entry["n_r"]), (
                row
            )


def _trajectory(n_frames: int, seed: int) -> np.ndarray:
    """(N, 4, 4) poses from random rotations about all axes and forward-ish steps."""
    rng = np.random.default_rng(seed)
    poses = [np.eye(4)]
    for _ in range(n_frames - 1):
        q = rng.normal(size=4) * np.array([1, 0.1, 0.1, 0.1]) + np.array([4, 0, 0, 0])
        w, x, y, z = q / np.linalg.norm(q)
        step = np.eye(4)
        step[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
        step[:3, 3] = rng.normal(0, 0.3, 3) + [0, 0, 1]
        poses.append(poses[-1] @ step)
    return np.stack(poses)


def _chain(relatives: np.ndarray, length: int = 5) -> np.ndarray:
    snippets = []
    for start in range(len(relatives) - length + 2):
        poses = [np.eye(4)]
        for relative in relatives[start : start + length - 1]:
            poses.append(poses[-1] @ relative)
        snippets.append(poses)
    return np.array(snippets)


def test_snippet_ate_of_ground_truth_is_zero_and_matches_evaluate_pose():
    """GT snippets as predictions give ATE 0; snippets chained from noisy relative poses score exactly what
    evaluate_pose gives for those relative poses (same snippets, same alignment)."""
    gt = _trajectory(12, 0)
    exact = np.array([[np.linalg.inv(gt[i]) @ gt[i + k] for k in range(5)] for i in range(8)])
    result = evaluate_pose_snippets(gt, exact)
    assert result["n_snippets"] == 8 and result["ate_mean"] == pytest.approx(0.0, abs=1e-12)
    upper = np.zeros((4, 4))
    upper[:3] = 1.0  # perturb R and t, keep the last row [0, 0, 0, 1]
    noisy = relative_poses(gt) + np.random.default_rng(1).normal(0, 0.05, (11, 4, 4)) * upper
    # Predictions must be rigid motions: replace each perturbed R by its nearest rotation (U V^T of its SVD).
    u, _, vt = np.linalg.svd(noisy[:, :3, :3])
    noisy[:, :3, :3] = u @ vt
    ours = evaluate_pose_snippets(gt, _chain(noisy))
    reference = evaluate_pose(gt, noisy)
    assert ours["ate_mean"] == pytest.approx(reference["ate_mean"], rel=1e-12)
    assert ours["ate_std"] == pytest.approx(reference["ate_std"], rel=1e-12)
    assert ours["ate_mean"] > 1e-3
    with pytest.raises(ValueError, match="7 snippets of 5 frames for 12 ground-truth frames: expected 8"):
        evaluate_pose_snippets(gt, exact[:7])


FAKE_RESULTS = [
    {
        "row": "monodepth2_416x128",
        "kind": "depth",
        "steps": 100,
        "resolution": "192x64",
        "metrics": {"abs_rel": 0.2, "sq_rel": 2.0, "rmse": 7.0, "rmse_log": 0.3, "a1": 0.6, "a2": 0.8, "a3": 0.9},
    },
    {
        "row": "monodepth2_416x128_wcl",
        "kind": "depth",
        "steps": 100,
        "resolution": "192x64",
        "metrics": {
            "abs_rel": 0.1875,
            "sq_rel": 1.5,
            "rmse": 6.5,
            "rmse_log": 0.28,
            "a1": 0.65,
            "a2": 0.85,
            "a3": 0.95,
        },
    },
]


def test_markdown_table_for_two_depth_rows():
    """Each row: our line, then the paper's Table 1 line (3 decimals; 0.1875 rounds half to even: 0.188)."""
    expected = "\n".join(
        [
            "# PLG-IN reproduction",
            "",
            "**Synthetic data** (`plgin_train.data.synthetic`), small scale on the CPU: these numbers show the pipeline "  # noqa: E501
            "end to end and are **not comparable** with the paper's KITTI numbers.",
            "",
            "## Depth (Eigen protocol, median scaling, depth < 80 m)",
            "",
            "| row | method | size | WCL | source | steps | Abs Rel | Sq Rel | RMSE | RMSE log | δ<1.25 | δ<1.25² | δ<1.25³ |",  # noqa: E501
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            "| monodepth2_416x128 | monodepth2 | 192x64 | no | ours | 100 | 0.200 | 2.000 | 7.000 | 0.300 | 0.600 | 0.800 | 0.900 |",  # noqa: E501
            "|  |  | 416x128 |  | paper (Table 1) |  | 0.128 | 1.087 | 5.171 | 0.204 | 0.855 | 0.953 | 0.978 |",
            "| monodepth2_416x128_wcl | monodepth2 + WCL | 192x64 | yes | ours | 100 | 0.188 | 1.500 | 6.500 | 0.280 | 0.650 | 0.850 | 0.950 |",  # noqa: E501
            "|  |  | 416x128 |  | paper (Table 1) |  | 0.123 | 0.920 | 4.990 | 0.201 | 0.858 | 0.953 | 0.980 |",
            "",
        ]
    )
    assert format_results_markdown(FAKE_RESULTS, PAPER, synthetic=True) == expected


def test_markdown_table_for_pose_and_ablation_rows():
    """Pose cells are mean ± std with 4 decimals, '–' where a sequence was not evaluated; an ablation row
    (only in Table 3) names lambda_w and the grid; the constant-depth floor closes the depth table."""
    floor = dict(zip(METRICS, (0.5, 5.0, 10.0, 0.6, 0.3, 0.5, 0.7)))
    results = [
        {
            "row": "ablation/wcl_lambda0.1",
            "kind": "depth",
            "steps": 5,
            "resolution": "416x128",
            "metrics": {**FAKE_RESULTS[0]["metrics"], "constant_baseline": floor},
        },
        {
            "row": "zhou_odom",
            "kind": "pose",
            "steps": 7,
            "resolution": "416x128",
            "metrics": {"09": {"ate_mean": 0.03125, "ate_std": 0.02, "n_snippets": 1587}},
        },
    ]
    lines = format_results_markdown(results, PAPER, synthetic=False).split("\n")
    assert lines[2].startswith("KITTI: depth on the Eigen test split")
    assert "| ablation/wcl_lambda0.1 | monodepth2 + WCL (λ 0.1, n_c 16, n_r 4) | 416x128 | yes | ours | 5 |" in lines[8]
    assert (
        lines[9] == "|  |  | 416x128 |  | paper (Table 3) |  | 0.127 | 0.995 | 5.039 | 0.204 | 0.853 | 0.954 | 0.979 |"
    )
    assert (
        lines[10]
        == "| constant depth | floor: the best constant map |  |  | ours |  | 0.500 | 5.000 | 10.000 | 0.600 | 0.300 | 0.500 | 0.700 |"  # noqa: E501
    )
    assert lines[-5:] == [
        "| row | method | size | WCL | source | steps | seq 09 | seq 10 |",
        "|---|---|---|---|---|---|---|---|",
        "| zhou_odom | Zhou et al. | 416x128 | no | ours | 7 | 0.0312 ± 0.0200 | – |",
        "|  |  | 416x128 |  | paper (Table 2) |  | 0.0210 ± 0.0170 | 0.0200 ± 0.0150 |",
        "",
    ]


def test_report_files_and_missing_matplotlib(tmp_path, monkeypatch, capsys):
    """write_report writes the markdown and JSON always, and without matplotlib skips the figure saying so."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    monkeypatch.setitem(sys.modules, "matplotlib.backends.backend_agg", None)
    written = write_report(FAKE_RESULTS, PAPER, tmp_path, synthetic=True)
    assert written == [tmp_path / "results.md", tmp_path / "results.json"]
    assert not (tmp_path / "figure1.png").exists()
    assert "matplotlib is not installed: figure1.png skipped" in capsys.readouterr().out
    assert json.loads((tmp_path / "results.json").read_text()) == {"synthetic": True, "rows": FAKE_RESULTS}
    assert (tmp_path / "results.md").read_text() == format_results_markdown(FAKE_RESULTS, PAPER, synthetic=True)


def test_figure1_is_written(tmp_path):
    path = tmp_path / "figure1.png"
    assert plot_figure1(FAKE_RESULTS, PAPER, path)
    with Image.open(path) as image:
        assert image.format == "PNG" and image.size == (1320, 540)  # 11 x 4.5 inches at 120 dpi
        assert len(np.unique(np.asarray(image.convert("RGB")).reshape(-1, 3), axis=0)) > 10  # not blank
    assert not plot_figure1([r | {"kind": "pose"} for r in FAKE_RESULTS], PAPER, tmp_path / "none.png")
    assert not (tmp_path / "none.png").exists()


def test_synthetic_reproduction_end_to_end(synthetic_raw_root, synthetic_odom_root, tmp_path, capsys):
    """One training step per row on the session's synthetic data (a depth row and Zhou's 5-frame pose row),
    then the report; a second call reuses the checkpoint instead of training."""
    out = tmp_path / "repro"
    args = [
        "--rows",
        "monodepth2_416x128,zhou_odom",
        "--synthetic",
        "--kitti_raw",
        str(synthetic_raw_root),
        "--kitti_odom",
        str(synthetic_odom_root),
        "--steps",
        "1",
        "--out",
        str(out),
        "--device",
        "cpu",
        "--no_progress",
        "data.height=64",
        "data.width=192",
        "train.batch_size=2",
        "train.num_workers=0",
        "output.tensorboard=false",
        "val.max_batches=1",
    ]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "**Synthetic data**" in printed and "| zhou_odom | Zhou et al. | 192x64 | no | ours | 1 |" in printed
    report = json.loads((out / "results.json").read_text())
    assert report["synthetic"] is True
    depth, pose = report["rows"]
    assert (depth["row"], depth["kind"], depth["steps"], depth["resolution"]) == (
        "monodepth2_416x128",
        "depth",
        1,
        "192x64",
    )
    assert depth["metrics"]["n_images"] == 20 and all(math.isfinite(depth["metrics"][m]) for m in METRICS)
    assert depth["metrics"]["constant_baseline"]["n_images"] == 20  # 2 test drives of two dates x 10 lines
    assert list(pose["metrics"]) == ["02", "03"]  # both test sequences, each 14 frames: 10 5-frame snippets
    assert all(pose["metrics"][sequence]["n_snippets"] == 14 - 4 for sequence in ("02", "03"))
    assert (out / "results.md").read_text().startswith("# PLG-IN reproduction")
    assert (out / "figure1.png").is_file()
    checkpoint = out / "monodepth2_416x128" / "checkpoints" / "step_00000001.pt"
    settings = Reproduction(out=out, kitti_raw=synthetic_raw_root, steps=1, synthetic=True)
    assert train_row("monodepth2_416x128", "depth", settings) == checkpoint
    assert "reusing" in capsys.readouterr().out


def _trained_losses(row: str, settings: Reproduction) -> list[dict]:
    return load_config(CONFIGS_DIR / f"{row}.yaml", settings.row_overrides(row, row_kind(row))).losses


def test_synthetic_mode_turns_off_the_losses_that_fail_from_scratch(tmp_path):
    """--synthetic trains without auto-masking and with Zhou's smoothness at 0.01 (SYNTHETIC_LOSSES: settings that
    fail from scratch on the synthetic data); --paper_losses, KITTI mode and a user's override keep what they say."""
    roots = {"kitti_raw": tmp_path / "raw", "kitti_odom": tmp_path / "odom"}
    synthetic = Reproduction(out=tmp_path, synthetic=True, **roots)
    for row in ("monodepth2_416x128", "monodepth2_416x128_wcl", "monodepth2_odom_416x128"):
        assert [e.get("automask") for e in _trained_losses(row, synthetic) if "automask" in e] == [False]
    for row in ("zhou", "zhou_odom"):
        paper = load_yaml_chain(CONFIGS_DIR / f"{row}.yaml")["losses"]
        trained = _trained_losses(row, synthetic)
        assert [e["weight"] for e in trained if e["name"] == "second_order_smoothness"] == [0.01]
        # nothing else moves
        assert [e for e in trained if e["name"] != "second_order_smoothness"] == [
            e for e in paper if e["name"] != "second_order_smoothness"
        ]
    assert _trained_losses("vid2depth", synthetic) == load_yaml_chain(CONFIGS_DIR / "vid2depth.yaml")["losses"]
    paper_losses = Reproduction(out=tmp_path, synthetic=True, paper_losses=True, **roots)
    for kept in (paper_losses, Reproduction(out=tmp_path, **roots)):
        assert _trained_losses("monodepth2_416x128", kept)[0]["automask"] is True
        assert _trained_losses("zhou", kept)[2]["weight"] == 0.5
    user = Reproduction(out=tmp_path, synthetic=True, overrides=["losses.0.automask=true"], **roots)
    assert _trained_losses("monodepth2_416x128", user)[0]["automask"] is True


def test_reproduce_input_errors(tmp_path, capsys):
    assert main(["--rows", "no_such_row", "--out", str(tmp_path)]) == 1
    assert "no config for row 'no_such_row'" in capsys.readouterr().err
    assert main(["--rows", "monodepth2_416x128", "--out", str(tmp_path)]) == 1
    assert "depth rows need --kitti_raw (or --synthetic)" in capsys.readouterr().err
    assert main(["--rows", "zhou_odom", "--kitti_raw", str(tmp_path), "--out", str(tmp_path)]) == 1
    assert "pose rows need --kitti_odom" in capsys.readouterr().err
    assert main(["--out", str(tmp_path)]) == 1
    assert "--rows is required" in capsys.readouterr().err


def test_kitti_mode_evaluation(synthetic_raw_root, synthetic_odom_root, tmp_path):
    """Without --synthetic: depth against the exported legacy GT of the config's eval.split (written next to
    the split's test_files.txt on first use: LiDAR x, monodepth2 rounding, so it differs from the camera-z
    maps the dataset projects), pose on sequences 09 and 10 (here links to the synthetic test sequence),
    where a pairwise network's snippet ATE equals evaluate_pose of its relative poses."""
    split = tmp_path / "split"
    shutil.copytree(synthetic_raw_root / "splits", split)
    odom = tmp_path / "odom"
    for name in ("09", "10"):
        (odom / "sequences").mkdir(parents=True, exist_ok=True)
        (odom / "poses").mkdir(exist_ok=True)
        (odom / "sequences" / name).symlink_to(synthetic_odom_root / "sequences" / "02")
        shutil.copy(synthetic_odom_root / "poses" / "02.txt", odom / "poses" / f"{name}.txt")
    cfg = load_config(
        None,
        [
            f"data.path={synthetic_raw_root}",
            f"data.split={split}",
            f"eval.split={split}",
            "data.png=true",
            "data.height=64",
            "data.width=192",
        ],
    )
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    settings = Reproduction(out=tmp_path, kitti_raw=synthetic_raw_root, kitti_odom=odom, progress=False)
    metrics = evaluate_depth_row(model, cfg, settings, torch.device("cpu"))
    legacy = load_gt_depths(split / "gt_depths.npz")
    assert len(legacy) == metrics["n_images"] == 20
    synthetic = evaluate_depth_row(
        model,
        cfg,
        Reproduction(out=tmp_path, kitti_raw=synthetic_raw_root, synthetic=True, progress=False),
        torch.device("cpu"),
    )
    assert metrics["abs_rel"] != pytest.approx(synthetic["abs_rel"], rel=1e-3)
    pose = evaluate_pose_row(model, cfg, settings, torch.device("cpu"))
    assert sorted(pose) == ["09", "10"] and pose["09"] == pose["10"]
    reference = evaluate_pose(load_gt_poses(odom, "09"), model_relative_poses(model, cfg, odom, "09", progress=False))
    assert pose["09"]["n_snippets"] == reference["n_snippets"] == 10
    assert pose["09"]["ate_mean"] == pytest.approx(reference["ate_mean"], rel=1e-9)
