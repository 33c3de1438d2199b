"""Checkpoint inference: disparities of a split, any images, and ego-motion in the poses/NN.txt convention."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from plgin_train.config import config_to_dict, load_config
from plgin_train.data.augment import resize_image
from plgin_train.data.kitti import read_image
from plgin_train.data.splits import read_split
from plgin_train.eval.pose import evaluate_pose, load_gt_poses
from plgin_train.eval.predict import (
    colorize_disparity,
    evaluation_disparity,
    load_checkpoint_model,
    main,
    predict_disparities,
    predict_images,
    predict_relative_poses,
    predict_snippet_poses,
)
from plgin_train.model import build_model
from plgin_train.trainer import Trainer

HEIGHT, WIDTH = 64, 192
SEQUENCE = "02"  # the synthetic odometry fixture's test sequence


def _overrides(root: Path, out: Path, *extra: str) -> list[str]:
    return [
        f"data.path={root}",
        f"data.split={root / 'splits'}",
        "data.png=true",
        f"data.height={HEIGHT}",
        f"data.width={WIDTH}",
        "train.batch_size=2",
        "train.num_workers=0",
        "train.max_steps=1",
        "output.tensorboard=false",
        "output.log_every=1000",
        "output.image_every=0",
        f"output.dir={out}",
        *extra,
    ]


def _save_checkpoint(model: torch.nn.Module, cfg, path: Path) -> Path:
    """A checkpoint in the trainer's format (the keys inference reads: model and config)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model": model.state_dict(), "config": config_to_dict(cfg), "step": 0}, path)
    return path


@pytest.fixture(scope="module")
def trained_run(synthetic_raw_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run folder with a checkpoint written by the trainer itself (the default monodepth2 model at 64x192;
    its initial weights, since inference does not care whether steps were taken)."""
    out = tmp_path_factory.mktemp("predict_run")
    Trainer(load_config(None, _overrides(synthetic_raw_root, out)), progress=False).save_checkpoint()
    return out


def _sequence_images(odom_root: Path) -> list[torch.Tensor]:
    """The test sequence's frames read and resized here, independently of the dataset class."""
    folder = odom_root / "sequences" / SEQUENCE / "image_2"
    return [resize_image(read_image(p), HEIGHT, WIDTH) for p in sorted(folder.glob("*.png"))]


def _assert_rigid(transforms: np.ndarray) -> None:
    rotations = transforms[:, :3, :3]
    np.testing.assert_allclose(
        rotations @ np.swapaxes(rotations, 1, 2), np.broadcast_to(np.eye(3), rotations.shape), atol=1e-6
    )
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-6)
    np.testing.assert_array_equal(transforms[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(transforms), 4)))


def _amplified_pose_checkpoint(trained_run: Path, path: Path, factor: float) -> Path:
    """The trained run with the pose decoder's last layer scaled, so that motions are large enough for the
    direction of a transform (inverse or not) to matter at test tolerances; factor 0 gives identity motion."""
    model, cfg = load_checkpoint_model(trained_run)
    layer = model.pose_net.decoder.last_layer
    with torch.no_grad():
        layer.weight.mul_(factor)
        layer.bias.mul_(factor)
    return _save_checkpoint(model, cfg, path)


def _constant_head_checkpoint(raw_root: Path, path: Path, depth: dict, bias: float) -> Path:
    """A checkpoint whose scale-0 disparity head has zero weights and bias ``bias``: every pixel of the
    network's scale-0 output is then ``sigmoid(bias)`` (resnet_depth) or ``alpha sigmoid(bias) + beta``
    (dispnet), whatever the image."""
    cfg = load_config(None, _overrides(raw_root, path.parent))
    cfg.model.depth = depth
    torch.manual_seed(0)
    model = build_model(cfg)
    net = model.depth_net
    head = net.decoder.disp_heads["0"][1] if depth["name"] == "resnet_depth" else net.disp_heads[-1]
    with torch.no_grad():
        head.weight.zero_()
        head.bias.fill_(bias)
    return _save_checkpoint(model, cfg, path)


@pytest.mark.parametrize(
    "depth, bias, expected",
    [
        # sigmoid(0) = 1/2: 1/100 + (1/0.1 - 1/100) / 2 = 0.01 + 9.99 / 2 = 5.005 (depth 0.1998)
        ({"name": "resnet_depth", "num_layers": 18}, 0.0, 5.005),
        # the quickstart's range: 1/10 + (1/0.01 - 1/10) / 2 = 0.1 + 99.9 / 2 = 50.05
        ({"name": "resnet_depth", "num_layers": 18, "min_depth": 0.01, "max_depth": 10.0}, 0.0, 50.05),
        # sigmoid(ln 3) = 3/4: 1/100 + 9.99 * 3/4 = 7.5025
        ({"name": "resnet_depth", "num_layers": 18}, float(np.log(3.0)), 7.5025),
        # Zhou et al.: disp = 10 sigmoid(ln 3) + 0.01 = 7.51 and depth = 1 / disp, so the evaluated disparity
        # is the network output itself
        ({"name": "dispnet"}, float(np.log(3.0)), 7.51),
    ],
    ids=["resnet_default_range", "resnet_quickstart_range", "resnet_sigmoid_3_4", "dispnet"],
)
def test_evaluated_depth_is_the_networks_disp_to_depth(synthetic_raw_root, tmp_path, depth, bias, expected):
    """The disparity handed to the evaluator is 1 / depth, with depth from the depth network's own rule
    (monodepth2 converts its sigmoid with disp_to_depth before evaluating): for a network whose scale-0 output
    is a known constant (see the parameters for the arithmetic) every pixel of every test image is that
    number, at the model's resolution and one map per test line; the raw sigmoid (0.5 or 0.75) would be the
    old, wrong value."""
    checkpoint = _constant_head_checkpoint(synthetic_raw_root, tmp_path / "constant.pt", depth, bias)
    split = synthetic_raw_root / "splits"
    disps = predict_disparities(checkpoint, str(synthetic_raw_root), str(split), "cpu", batch_size=4)
    assert disps.shape == (len(read_split(split, "test")), HEIGHT, WIDTH)
    np.testing.assert_allclose(disps, expected, rtol=1e-6)


def _ramp_network(model, monkeypatch, column_values: np.ndarray) -> None:
    """Replace the depth network's forward by one whose scale-0 output is ``column_values`` in every row,
    whatever the image (a network that does not mirror with its input, so that post-processing has work)."""
    ramp = torch.tensor(column_values, dtype=torch.float32)

    def forward(image: torch.Tensor) -> dict[int, torch.Tensor]:
        return {0: ramp.expand(image.shape[0], 1, image.shape[2], -1).clone()}

    monkeypatch.setattr(model.depth_net, "forward", forward)


def test_evaluated_depth_spans_min_and_max_depth_and_post_processes_scaled_disparity(trained_run, monkeypatch):
    """resnet_depth (min 0.1, max 100) whose sigmoid is the column ramp x = linspace(0, 1, W): disparity
    1/100 + 9.99 x, so the first column has depth max_depth = 100 and the last min_depth = 0.1 (the raw ramp
    would give infinite depth in column 0). Post-processing merges the *scaled* disparities d(x) and, for the
    mirrored image (same ramp), d(1 - x) mirrored back: the left 5 % of the columns take d(1 - x), the right
    5 % d(x), the middle (from 10 % to 90 %) their mean d(1/2) = 0.01 + 9.99 / 2 = 5.005 (monodepth2's
    batch_post_process_disparity on its disp_to_depth output)."""
    model, _ = load_checkpoint_model(trained_run)
    x = np.linspace(0.0, 1.0, WIDTH)
    _ramp_network(model, monkeypatch, x)
    image = torch.rand(2, 3, HEIGHT, WIDTH)
    with torch.no_grad():
        plain = evaluation_disparity(model, image)[:, 0].numpy()
        merged = evaluation_disparity(model, image, post_process=True)[:, 0].numpy()
    scaled = 0.01 + 9.99 * x
    np.testing.assert_allclose(plain, np.broadcast_to(scaled, plain.shape), rtol=1e-6)
    assert 1.0 / plain[0, 0, 0] == pytest.approx(100.0, rel=1e-6)
    assert 1.0 / plain[0, 0, -1] == pytest.approx(0.1, rel=1e-6)
    left, right, middle = x <= 0.05, x >= 0.95, (x >= 0.1) & (x <= 0.9)
    np.testing.assert_allclose(
        merged[..., left], np.broadcast_to((0.01 + 9.99 * (1 - x))[left], merged[..., left].shape), rtol=1e-6
    )
    np.testing.assert_allclose(merged[..., right], np.broadcast_to(scaled[right], merged[..., right].shape), rtol=1e-6)
    np.testing.assert_allclose(merged[..., middle], 5.005, rtol=1e-6)


@pytest.mark.parametrize(
    "depth", [{"name": "resnet_depth", "num_layers": 18}, {"name": "dispnet"}], ids=["resnet", "dispnet"]
)
def test_test_time_and_validation_depth_agree(synthetic_raw_root, tmp_path, depth):
    """Validation scores the model's ("depth", 0, 0) (model.forward); test, reproduce and the scripts score
    1 / evaluation_disparity. On the same images, for both network families, they are the same depth."""
    cfg = load_config(None, _overrides(synthetic_raw_root, tmp_path))
    cfg.model.depth = depth
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    image = torch.rand(2, 3, HEIGHT, WIDTH)
    with torch.no_grad():
        outputs = model({("color_aug", f, 0): image for f in cfg.data.frame_ids})
        tested = 1.0 / evaluation_disparity(model, image)
    torch.testing.assert_close(tested, outputs[("depth", 0, 0)], rtol=1e-6, atol=0)


def test_load_checkpoint_model_rebuilds_architecture_and_weights(trained_run):
    """The run folder resolves to its newest checkpoint; every tensor equals the saved one; the networks are
    the configured ones; the model is in eval mode."""
    files = sorted((trained_run / "checkpoints").glob("step_*.pt"))
    assert [f.name for f in files] == ["step_00000000.pt"]
    saved = torch.load(files[-1], map_location="cpu", weights_only=True)["model"]
    model, cfg = load_checkpoint_model(trained_run)
    assert type(model.depth_net).__name__ == "ResnetDepthNet" and type(model.pose_net).__name__ == "ResnetPoseNet"
    assert (cfg.data.height, cfg.data.width) == (HEIGHT, WIDTH)
    assert not model.training
    state = model.state_dict()
    assert state.keys() == saved.keys()
    for key, value in saved.items():
        torch.testing.assert_close(state[key], value, rtol=0, atol=0)
    # and the comparison is not between two default initialisations: another seed gives other weights
    torch.manual_seed(123)
    fresh = build_model(cfg).state_dict()
    assert any(not torch.equal(fresh[k], saved[k]) for k in saved if saved[k].is_floating_point())


def test_relative_poses_are_inverses_of_predict_pair(trained_run, synthetic_odom_root, tmp_path):
    """predict_pair(I_t, I_t+1) maps camera-t points into camera t+1 = ("T", t, t+1); the poses/NN.txt
    delta inv(P_t) P_t+1 maps camera-t+1 points into camera t, so it is the matrix inverse (np.linalg.inv
    here, an exact rigid inverse in the code)."""
    checkpoint = _amplified_pose_checkpoint(trained_run, tmp_path / "amplified.pt", 50.0)
    relatives = predict_relative_poses(checkpoint, synthetic_odom_root, SEQUENCE, "cpu", batch_size=3, progress=False)
    images = _sequence_images(synthetic_odom_root)
    assert relatives.shape == (len(images) - 1, 4, 4)
    _assert_rigid(relatives)
    model, _ = load_checkpoint_model(checkpoint)
    with torch.no_grad():
        pairs = np.stack(
            [model.pose_net.predict_pair(a[None], b[None])[0].double().numpy() for a, b in zip(images[:-1], images[1:])]
        )
    np.testing.assert_allclose(relatives, np.linalg.inv(pairs), atol=1e-5)
    # the motions are large enough that the direction is tested
    assert np.abs(relatives - pairs).max() > 1e-2


def test_identity_pose_network_scores_the_no_motion_ate(trained_run, synthetic_odom_root, tmp_path):
    """A zeroed last layer predicts axis-angle 0 and translation 0: every relative pose is I. With no
    predicted motion each snippet's aligned prediction sits at the first GT position, so its ATE is
    sqrt(sum_k ||p_k - p_0||^2) / 5 with p_k the positions of inv(P_i) P_{i+k} (p_0 = 0); the sequence's
    value is the mean over the N - 4 snippets, computed here from poses/NN.txt."""
    checkpoint = _amplified_pose_checkpoint(trained_run, tmp_path / "identity.pt", 0.0)
    relatives = predict_relative_poses(checkpoint, synthetic_odom_root, SEQUENCE, progress=False)
    np.testing.assert_allclose(relatives, np.broadcast_to(np.eye(4), relatives.shape), atol=1e-12)
    gt = load_gt_poses(synthetic_odom_root, SEQUENCE)
    errors = []
    for start in range(len(gt) - 4):
        positions = np.array([np.linalg.inv(gt[start]) @ gt[start + k] for k in range(5)])[:, :3, 3]
        errors.append(np.sqrt(np.sum(positions**2)) / 5)
    result = evaluate_pose(gt, relatives)
    assert result["n_snippets"] == len(errors) == len(gt) - 4
    assert result["ate_mean"] == pytest.approx(np.mean(errors), rel=1e-9)
    assert result["ate_mean"] > 0.05  # the synthetic car moves ~1 m per frame


def _multi_frame_checkpoint(raw_root: Path, path: Path, pose: dict, frame_ids: list[int], factor: float) -> Path:
    cfg = load_config(None, _overrides(raw_root, path.parent, f"data.frame_ids={frame_ids}"))
    cfg.model.pose = pose
    cfg.model.depth = {"name": "resnet_depth", "num_layers": 18}
    torch.manual_seed(0)
    model = build_model(cfg)
    with torch.no_grad():
        for parameter in model.pose_net.parameters():
            parameter.mul_(factor)  # larger motions than the 0.01-scaled initialisation
    return _save_checkpoint(model, cfg, path)


def test_posexpnet_snippets_and_relative_poses(synthetic_raw_root, synthetic_odom_root, tmp_path):
    """Zhou's 5-frame protocol: the snippet starting at frame i is predicted from [I_i .. I_i+4] with target
    I_i+2. predict_snippet gives T_k = ("T", 0, f_k) for f = -2, -1, 1, 2; the pose of frame f in the target's
    coordinates is A_f = inv(T_f), and in the first frame's coordinates inv(A_-2) A_f = T_-2 inv(T_f).
    Relative poses: pair (t, t+1) for 2 <= t <= N-3 comes from the window of target t, A_1 = inv(T_1); pair 0
    from the window of target 2, inv(A_-2) A_-1 = T_-2 inv(T_-1); pair N-2 from the window of target N-3,
    inv(A_1) A_2 = T_1 inv(T_2)."""
    checkpoint = _multi_frame_checkpoint(
        synthetic_raw_root, tmp_path / "zhou.pt", {"name": "posexpnet", "explainability": False}, [0, -2, -1, 1, 2], 1.6
    )
    snippets = predict_snippet_poses(checkpoint, synthetic_odom_root, SEQUENCE, "cpu", batch_size=4, progress=False)
    relatives = predict_relative_poses(checkpoint, synthetic_odom_root, SEQUENCE, "cpu", batch_size=4, progress=False)
    images = _sequence_images(synthetic_odom_root)
    n = len(images)
    assert snippets.shape == (n - 4, 5, 4, 4) and relatives.shape == (n - 1, 4, 4)
    _assert_rigid(relatives)
    model, _ = load_checkpoint_model(checkpoint)
    with torch.no_grad():
        T = [
            model.pose_net.predict_snippet([im[None] for im in images[i : i + 5]])[0].double().numpy()
            for i in range(n - 4)
        ]
    inv = np.linalg.inv
    for i in range(n - 4):
        to_source = {-2: T[i][0], -1: T[i][1], 0: np.eye(4), 1: T[i][2], 2: T[i][3]}
        expected = np.stack([to_source[-2] @ inv(to_source[f]) for f in (-2, -1, 0, 1, 2)])
        np.testing.assert_allclose(snippets[i], expected, atol=1e-5)
    np.testing.assert_allclose(snippets[:, 0], np.broadcast_to(np.eye(4), (n - 4, 4, 4)), atol=1e-6)
    for t in range(2, n - 2):
        np.testing.assert_allclose(relatives[t], inv(T[t - 2][2]), atol=1e-5)
    np.testing.assert_allclose(relatives[0], T[0][0] @ inv(T[0][1]), atol=1e-5)
    np.testing.assert_allclose(relatives[n - 2], T[n - 5][2] @ inv(T[n - 5][3]), atol=1e-5)
    assert np.abs(relatives[2] - T[0][2]).max() > 1e-2  # not the un-inverted transform


def test_posecnn_relative_poses_use_the_forward_pass(synthetic_raw_root, synthetic_odom_root, tmp_path):
    """A multi-frame network without predict_snippet (posecnn, frames [0, -1, 1]) goes through forward:
    for 1 <= t <= N-2 the pair (t, t+1) is inv(("T", 0, 1)) of the window [I_t-1, I_t, I_t+1]."""
    checkpoint = _multi_frame_checkpoint(
        synthetic_raw_root, tmp_path / "posecnn.pt", {"name": "posecnn"}, [0, -1, 1], 3.0
    )
    relatives = predict_relative_poses(checkpoint, synthetic_odom_root, SEQUENCE, progress=False)
    images = _sequence_images(synthetic_odom_root)
    model, _ = load_checkpoint_model(checkpoint)
    t = 5
    with torch.no_grad():
        out = model.pose_net({-1: images[t - 1][None], 0: images[t][None], 1: images[t + 1][None]}, [0, -1, 1])
    np.testing.assert_allclose(relatives[t], np.linalg.inv(out[("T", 0, 1)][0].double().numpy()), atol=1e-5)
    assert relatives.shape == (len(images) - 1, 4, 4)


def test_checkpoint_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint at .*missing"):
        load_checkpoint_model(tmp_path / "missing")
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        load_checkpoint_model(tmp_path)  # a folder without checkpoints/
    text = tmp_path / "notes.pt"
    text.write_text("not a checkpoint")
    with pytest.raises(ValueError, match="notes.pt is not a plgin-train checkpoint"):
        load_checkpoint_model(text)
    weights_only = tmp_path / "weights.pt"
    torch.save({"model": {}}, weights_only)
    with pytest.raises(ValueError, match="weights.pt is not a plgin-train checkpoint .*missing 'config'"):
        predict_relative_poses(weights_only, tmp_path, "09")


def _write_png(path: Path, height: int, width: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    Image.fromarray(rng.integers(0, 256, (height, width, 3), dtype=np.uint8)).save(path)


def test_predict_images_any_size(trained_run, tmp_path):
    """Outputs per image at the image's own size: depth (H, W) float32, colour map W x H, pair 2W x H. For an
    image already at the model's 64x192 nothing is resized, so depth = disp_to_depth(network disparity)."""
    inputs = tmp_path / "in"
    inputs.mkdir()
    _write_png(inputs / "small.png", 50, 70, 0)
    _write_png(inputs / "wide.png", 120, 400, 1)
    _write_png(inputs / "native.png", HEIGHT, WIDTH, 2)
    written = predict_images(trained_run, inputs, tmp_path / "out", device="cpu", batch_size=2, progress=False)
    assert [w["image"].name for w in written] == ["native.png", "small.png", "wide.png"]
    for name, (h, w) in {"small": (50, 70), "wide": (120, 400), "native": (HEIGHT, WIDTH)}.items():
        depth = np.load(tmp_path / "out" / f"{name}_depth.npy")
        assert depth.shape == (h, w) and depth.dtype == np.float32
        assert np.all(np.isfinite(depth)) and depth.min() > 0
        with (
            Image.open(tmp_path / "out" / f"{name}_disp.png") as disp,
            Image.open(tmp_path / "out" / f"{name}_pair.png") as pair,
        ):
            assert disp.size == (w, h) and disp.mode == "RGB"
            assert pair.size == (2 * w, h)
            left = np.asarray(pair)[:, :w]
    np.testing.assert_array_equal(left, np.asarray(Image.open(inputs / "native.png")))
    model, _ = load_checkpoint_model(trained_run)
    with torch.no_grad():
        image = read_image(inputs / "native.png")[None]
        expected = model.depth_net.disp_to_depth(model.predict_depth(image)[0])[0, 0].numpy()
    np.testing.assert_allclose(np.load(tmp_path / "out" / "native_depth.npy"), expected, rtol=1e-5)


def test_predict_script_main_and_input_errors(trained_run, tmp_path, capsys):
    image = tmp_path / "one.png"
    _write_png(image, 40, 60, 3)
    assert (
        main(["--checkpoint", str(trained_run), "--input", str(image), "--out", str(tmp_path / "o"), "--device", "cpu"])
        == 0
    )
    assert np.load(tmp_path / "o" / "one_depth.npy").shape == (40, 60)
    assert "relative" in capsys.readouterr().out
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match=r"no images \(\*\.png, \*\.jpg, \*\.jpeg\) found in .*empty"):
        predict_images(trained_run, empty, tmp_path / "o2", device="cpu", progress=False)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "bad.png").write_bytes(b"not a png")
    with pytest.raises(OSError, match="cannot read image .*bad.png"):
        predict_images(trained_run, broken, tmp_path / "o3", device="cpu", progress=False)
    with pytest.raises(SystemExit, match="no images"):
        main(["--checkpoint", str(trained_run), "--input", str(empty), "--out", str(tmp_path / "o4")])


@pytest.mark.parametrize("matplotlib_installed", [True, False])
def test_colour_map_brightens_with_disparity(monkeypatch, matplotlib_installed):
    """magma (matplotlib) or the built-in fallback: uint8 RGB, a ramp of disparity gets brighter from far
    (small disparity) to near, and values above the 95th percentile saturate at the top colour."""
    if not matplotlib_installed:
        monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes "import matplotlib" raise ImportError
    disp = np.tile(np.linspace(0.01, 1.0, 100), (4, 1))
    colour = colorize_disparity(disp)
    assert colour.shape == (4, 100, 3) and colour.dtype == np.uint8
    brightness = colour[0].astype(int).sum(axis=1)
    assert brightness[0] < brightness[50] < brightness[94]
    np.testing.assert_array_equal(colour[0, 96], colour[0, 99])


def _depth_diagnostics():
    """scripts/depth_diagnostics.py as a module (scripts/ is not a package)."""
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "scripts" / "depth_diagnostics.py"
    spec = importlib.util.spec_from_file_location("depth_diagnostics", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_depth_diagnostics_spearman_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    diagnostics = _depth_diagnostics()
    rng = np.random.default_rng(0)
    a = rng.random(50)
    b = a + 0.3 * rng.random(50)
    b[:10] = b[0]  # ties, averaged by both
    assert diagnostics.spearman(a, b) == pytest.approx(stats.spearmanr(a, b).statistic, abs=1e-12)
    assert diagnostics.spearman(a, 2 * a + 1) == pytest.approx(1.0)
    assert diagnostics.spearman(a, -a) == pytest.approx(-1.0)


def test_depth_diagnostics_row_scores_the_network_depth_and_the_raw_sigmoid(trained_run):
    """The row's Abs Rel is evaluate_model_depth's; its "1 / sigmoid" Abs Rel is the evaluator run on the
    raw network output (the sigmoid, read here from predict_depth directly) taken as a disparity."""
    from plgin_train.data.build import build_dataset
    from plgin_train.eval.depth import evaluate_depth_maps, evaluate_model_depth
    from plgin_train.eval.predict import predict_split_disparities

    diagnostics = _depth_diagnostics()
    row = diagnostics.diagnose(str(trained_run), "cpu", None, None)
    model, cfg = load_checkpoint_model(trained_run, "cpu")
    split = cfg.eval.split or cfg.data.split
    assert row["abs_rel"] == pytest.approx(evaluate_model_depth(model, cfg, split, "cpu", progress=False)["abs_rel"])
    disps, gts = predict_split_disparities(model, cfg, split, "cpu", progress=False, load_depth=True)
    sigmoids = []
    dataset = build_dataset(cfg.data, "test", is_train=False, frame_ids=[0], split=split, scales=[0])
    with torch.no_grad():
        for index in range(len(dataset)):
            image = dataset[index][("color", 0, 0)][None]
            sigmoids.append(model.predict_depth(image)[0][0, 0].numpy())
    raw = evaluate_depth_maps(gts, np.stack(sigmoids))
    assert row["raw_abs_rel"] == pytest.approx(raw["abs_rel"], rel=1e-4)
    assert 0.0 <= row["at_min_depth"] <= 1.0 and 0.0 < row["median_over_max"] <= 1.0
    assert -1.0 <= row["spearman"] <= 1.0 and row["top_bottom_gt"] > 0
