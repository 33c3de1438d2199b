"""Comparisons over seeds: the statistics on hand-made numbers, the range fractions, and a tiny end-to-end run."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from plgin_train.config import load_config
from plgin_train.eval.depth import METRIC_NAMES, depth_bounds, depth_range_fractions
from plgin_train.experiments.compare import (
    format_markdown,
    main,
    paired_bootstrap,
    parse_arguments,
    parse_entry,
    parse_seeds,
    run_folder,
    run_overrides,
    seed_mean_std,
    summarize,
)
from plgin_train.experiments.runs import train_or_resume
from plgin_train.networks import build_network
from plgin_train.resources import CONFIGS_DIR

#: Test lines of the session's raw tree: 2 test drives (one per date) x 10 frames with neighbours.
N_TEST_LINES = 20


# --------------------------------------------------------------------------------------------- statistics
def test_seed_mean_std_by_hand():
    """[1, 2, 3, 4]: mean 2.5, squared deviations 2.25 + 0.25 + 0.25 + 2.25 = 5, sample std sqrt(5 / 3)."""
    assert seed_mean_std([1, 2, 3, 4]) == pytest.approx({"mean": 2.5, "std": math.sqrt(5 / 3)})
    assert seed_mean_std([0.7]) == {"mean": 0.7, "std": 0.0}
    with pytest.raises(ValueError, match="no values"):
        seed_mean_std([])


def test_bootstrap_over_two_seeds_by_hand():
    """Per-seed differences 0.1 and 0.3, the same on every image: a replicate's mean is the mean of two
    seeds drawn with replacement, 0.1 / 0.2 / 0.3 with probabilities 1/4, 1/2, 1/4 (the image draws do not
    matter), so the 2.5 % and 97.5 % quantiles are 0.1 and 0.3 and the estimate is 0.2."""
    a = np.zeros((2, 5))
    b = np.array([[0.1] * 5, [0.3] * 5])
    result = paired_bootstrap(a, b, replicates=4000)
    assert result == pytest.approx({"mean": 0.2, "low": 0.1, "high": 0.3, "seeds": 2, "images": 5})
    # b - a: swapping the configs flips the sign and the interval
    assert paired_bootstrap(b, a, replicates=4000) == pytest.approx(
        {"mean": -0.2, "low": -0.3, "high": -0.1, "seeds": 2, "images": 5}
    )


def test_bootstrap_over_images_matches_the_normal_interval():
    """One seed, 400 images with differences +1 and -1 alternately: the mean is 0 and a bootstrap mean over
    400 draws has standard deviation 1 / sqrt(400) = 0.05, so the 95 % interval is about +-1.96 x 0.05."""
    diff = np.tile([1.0, -1.0], 200)[None]
    result = paired_bootstrap(np.zeros_like(diff), diff, replicates=20000, seed=3)
    assert result["mean"] == 0.0
    assert result["low"] == pytest.approx(-0.098, rel=0.08)
    assert result["high"] == pytest.approx(0.098, rel=0.08)


def test_bootstrap_of_identical_runs_is_zero_and_input_errors():
    a = np.random.default_rng(0).random((3, 7))
    assert paired_bootstrap(a, a.copy()) == {"mean": 0.0, "low": 0.0, "high": 0.0, "seeds": 3, "images": 7}
    with pytest.raises(ValueError, match=r"\(seeds, images\) arrays of one shape"):
        paired_bootstrap(np.zeros((2, 3)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="level must be in"):
        paired_bootstrap(a, a, level=1.5)


def _fake_run(abs_rel_per_image: list[float], scale: float) -> dict:
    """A run result as :func:`evaluate_checkpoint` returns it, every metric equal to Abs Rel."""
    per_image = {name: list(abs_rel_per_image) for name in METRIC_NAMES}
    mean = float(np.mean(abs_rel_per_image))
    metrics = {name: mean for name in METRIC_NAMES} | {
        "median_scale": scale,
        "scale_std": 0.1,
        "at_min_depth": 0.0,
        "at_max_depth": 0.01,
        "n_images": 3,
    }
    return {"steps": 5, "metrics": metrics, "per_image": per_image, "constant_baseline": {"abs_rel": 0.5}}


def test_summary_of_hand_made_runs():
    """Config A: seeds 0 and 1 with image means 0.2 and 0.4; config B: 0.1 and 0.2. Means 0.3 and 0.15, sample
    stds sqrt(2 x 0.1^2) = 0.1414 and sqrt(2 x 0.05^2) = 0.0707; the paired difference B - A is the mean of
    the per-seed differences -0.1 and -0.2, i.e. -0.15, and its interval is the bootstrap of those values."""
    runs = {
        "A": {0: _fake_run([0.1, 0.2, 0.3], 2.0), 1: _fake_run([0.3, 0.4, 0.5], 3.0)},
        "B": {0: _fake_run([0.0, 0.1, 0.2], 2.5), 1: _fake_run([0.1, 0.2, 0.3], 3.5)},
    }
    summary = summarize(runs)
    a, b = summary["configs"]["A"], summary["configs"]["B"]
    assert a["per_seed"]["abs_rel"] == pytest.approx([0.2, 0.4])
    assert a["mean"]["abs_rel"] == pytest.approx(0.3) and a["std"]["abs_rel"] == pytest.approx(math.sqrt(0.02))
    assert b["mean"]["abs_rel"] == pytest.approx(0.15) and b["std"]["abs_rel"] == pytest.approx(math.sqrt(0.005))
    assert a["mean"]["median_scale"] == pytest.approx(2.5) and a["mean"]["constant_abs_rel"] == pytest.approx(0.5)
    (pair,) = summary["pairs"]
    assert (pair["a"], pair["b"], pair["seeds"]) == ("A", "B", [0, 1])
    difference = pair["difference"]["abs_rel"]
    assert difference["mean"] == pytest.approx(-0.15)
    expected = paired_bootstrap(
        np.array([[0.1, 0.2, 0.3], [0.3, 0.4, 0.5]]), np.array([[0.0, 0.1, 0.2], [0.1, 0.2, 0.3]])
    )
    assert difference == expected
    # the per-image differences are -0.1 (seed 0) and -0.2 (seed 1) on every image: seeds-only quantiles
    assert (difference["low"], difference["high"]) == pytest.approx((-0.2, -0.1))


def _with_regions(run: dict, moving: list[float]) -> dict:
    """``run`` with a moving region whose images have Abs Rel (and every metric) ``moving`` (NaN: no pixel) and a
    static region equal to the whole image."""
    kept = [v for v in moving if not math.isnan(v)]
    run = dict(run, metrics=dict(run["metrics"]))
    run["metrics"]["regions"] = {
        "moving": {name: float(np.mean(kept)) for name in METRIC_NAMES}
        | {"n_images": len(kept), "n_pixels": 7, "log_bias": 0.25},
        "static": {name: run["metrics"][name] for name in METRIC_NAMES}
        | {"n_images": 3, "n_pixels": 90, "log_bias": 0.0},
    }
    run["regions_per_image"] = {
        "moving": {name: list(moving) for name in METRIC_NAMES},
        "static": {name: list(run["per_image"][name]) for name in METRIC_NAMES},
    }
    return run


def test_region_summary_of_hand_made_runs():
    """Image 1 has no moving pixel (NaN). Moving Abs Rel of A: seeds (0.6 + 0.8) / 2 = 0.7 and (0.4 + 0.6) / 2 =
    0.5, mean 0.6, std sqrt(0.02); of B: 0.3 and 0.2. The paired difference is over images 0 and 2 only: per seed
    -0.4 and -0.3 (mean -0.35), the seeds-only quantiles of a constant-per-seed difference [-0.4, -0.3]."""
    nan = float("nan")
    runs = {
        "A": {
            0: _with_regions(_fake_run([0.1, 0.2, 0.3], 2.0), [0.6, nan, 0.8]),
            1: _with_regions(_fake_run([0.3, 0.4, 0.5], 3.0), [0.4, nan, 0.6]),
        },
        "B": {
            0: _with_regions(_fake_run([0.0, 0.1, 0.2], 2.5), [0.2, nan, 0.4]),
            1: _with_regions(_fake_run([0.1, 0.2, 0.3], 3.5), [0.1, nan, 0.3]),
        },
    }
    summary = summarize(runs)
    moving = summary["configs"]["A"]["regions"]["moving"]
    assert moving["mean"]["abs_rel"] == pytest.approx(0.6) and moving["std"]["abs_rel"] == pytest.approx(
        math.sqrt(0.02)
    )
    assert moving["n_images"] == 2
    assert summary["configs"]["B"]["regions"]["moving"]["mean"]["abs_rel"] == pytest.approx(0.25)
    (pair,) = summary["pairs"]
    difference = pair["regions"]["moving"]["abs_rel"]
    assert difference["images"] == 2 and difference["mean"] == pytest.approx(-0.35)
    assert (difference["low"], difference["high"]) == pytest.approx((-0.4, -0.3))
    # the static region is the whole image here: its difference is the whole image's
    assert pair["regions"]["static"]["abs_rel"] == pytest.approx(pair["difference"]["abs_rel"])
    text = format_markdown(summary)
    assert "| `A` | moving | 2 | 7 | 0.600 ± 0.141 |" in text
    assert "| `A` | static | 3 | 90 | 0.300 ± 0.141 | 0.300 ± 0.141 | 0.300 ± 0.141 | +0.000 ± 0.000 |" in text
    assert "| `A` | `B` | moving | -0.350 [-0.400, -0.300] * |" in text
    # runs without masks get no region tables
    assert "Per region" not in format_markdown(summarize({"A": {0: _fake_run([0.1, 0.2, 0.3], 2.0)}}))


# ------------------------------------------------------------------------------------------- range stats
def test_markdown_shows_a_spread_only_over_several_seeds():
    """Two seeds of A (Abs Rel 0.2, 0.4): 0.300 ± 0.141; one seed of B (0.15): 0.150, no "± 0.000"."""
    runs = {
        "A": {0: _fake_run([0.1, 0.2, 0.3], 2.0), 1: _fake_run([0.3, 0.4, 0.5], 3.0)},
        "B": {0: _fake_run([0.1, 0.15, 0.2], 2.5)},
    }
    rows = {}
    for line in format_markdown(summarize(runs)).splitlines():
        if line.startswith("| `"):
            rows.setdefault(line.split(" | ")[0], line)  # the per-config table comes before the pairs'
    assert rows["| `A`"].startswith("| `A` | 0,1 | 5 | 0.300 ± 0.141 |")
    assert rows["| `B`"].startswith("| `B` | 0 | 5 | 0.150 | ") and "±" not in rows["| `B`"]


def test_depth_range_fractions_by_hand():
    """Bounds [0.01, 10], 1 %: at the lower bound below 0.0101 (0.01, 0.01005), at the upper above 9.9
    (9.95, 10); 2 of 8 pixels each."""
    maps = [np.array([[0.01, 0.01005, 0.0102, 1.0]]), np.array([[5.0, 9.8, 9.95, 10.0]])]
    assert depth_range_fractions(maps, 0.01, 10.0) == {"at_min_depth": 0.25, "at_max_depth": 0.25}
    with pytest.raises(ValueError, match="0 < min_depth < max_depth"):
        depth_range_fractions(maps, 10.0, 0.01)


def test_depth_bounds_of_the_networks():
    """monodepth2's bounds are its min/max_depth; DispNet's disparity alpha sigmoid + beta lies in
    (beta, alpha + beta) = (0.01, 10.01), so its depth is in (1 / 10.01, 100)."""
    resnet = build_network(
        {"name": "resnet_depth", "num_layers": 18, "min_depth": 0.01, "max_depth": 10.0}, "model.depth", scales=[0]
    )
    assert depth_bounds(resnet) == (0.01, 10.0)
    dispnet = build_network({"name": "dispnet"}, "model.depth", scales=[0, 1, 2, 3])
    assert depth_bounds(dispnet) == pytest.approx((1 / 10.01, 100.0))
    with pytest.raises(ValueError, match="has no depth bounds"):
        depth_bounds(object())


# ------------------------------------------------------------------------------------------ command line
def test_entries_seeds_and_folders(tmp_path):
    entry = parse_entry("quickstart_wcl:losses.2.weight=0.0:losses.2.n_iters=1")
    assert entry.config.name == "quickstart_wcl.yaml"
    assert entry.overrides == ("losses.2.weight=0.0", "losses.2.n_iters=1")
    assert run_folder(tmp_path, entry.label, 3) == (
        tmp_path / "runs" / "quickstart_wcl_losses.2.weight=0.0_losses.2.n_iters=1" / "seed_3"
    )
    yaml_file = tmp_path / "mine.yaml"
    yaml_file.write_text("base: quickstart.yaml\n")
    assert parse_entry(str(yaml_file)).config == yaml_file
    with pytest.raises(FileNotFoundError, match="no config 'no_such'"):
        parse_entry("no_such")
    with pytest.raises(ValueError, match="overrides must be key=value"):
        parse_entry("quickstart:train.lr")
    assert parse_seeds("0,1,2") == [0, 1, 2] and parse_seeds("0-4") == [0, 1, 2, 3, 4]


def test_overrides_anywhere_on_the_command_line():
    """Overrides after --configs, between options or at the end all apply to every run; a colon keeps one
    with its config."""
    args = parse_arguments(
        [
            "--configs",
            "quickstart",
            "quickstart_wcl:losses.2.weight=0.0",
            "train.lr=1e-3",
            "--seeds",
            "0,1",
            "train.batch_size=2",
            "--out",
            "x",
            "val.every=5",
        ]
    )
    assert args.configs == ["quickstart", "quickstart_wcl:losses.2.weight=0.0"]
    assert args.overrides == ["train.lr=1e-3", "train.batch_size=2", "val.every=5"]
    assert args.seeds == [0, 1] and str(args.out) == "x"
    with pytest.raises(SystemExit):
        parse_arguments(["--configs", "train.lr=1e-3"])


def test_command_line_errors(tmp_path, capsys):
    assert main(["--configs", "no_such", "--out", str(tmp_path)]) == 1
    assert "no config 'no_such'" in capsys.readouterr().err
    assert main(["--configs", "quickstart", "--steps", "0", "--out", str(tmp_path)]) == 1
    assert "--steps must be at least 1" in capsys.readouterr().err
    assert main(["--configs", "quickstart", "quickstart", "--out", str(tmp_path)]) == 1
    assert "lists a config twice" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--configs", "quickstart", "--seeds", "0,0"])


def test_steps_decide_the_length_whatever_the_epochs(tmp_path):
    """5 epochs of the quickstart's 23 steps would end at 115 steps: with --steps 900 the epochs are lifted (also
    over a user's train.epochs), and without --steps the config's length stands."""
    args = parse_arguments(["--configs", "quickstart", "--steps", "900", "train.epochs=5"])
    cfg = load_config(CONFIGS_DIR / "quickstart.yaml", run_overrides(args, (), 3, tmp_path / "run"))
    assert (cfg.train.max_steps, cfg.train.epochs, cfg.train.seed) == (900, 1000000, 3)
    assert cfg.output.dir == str(tmp_path / "run")
    args = parse_arguments(["--configs", "quickstart"])
    cfg = load_config(CONFIGS_DIR / "quickstart.yaml", run_overrides(args, ("train.lr=1e-3",), 0, tmp_path / "run"))
    assert (cfg.train.max_steps, cfg.train.epochs, cfg.train.lr) == (600, 1000, 1e-3)


def test_a_run_that_ends_before_its_steps_is_an_error(synthetic_raw_root, tmp_path):
    """16 training samples in batches of 8 are 2 steps per epoch: one epoch cannot give 5 steps, and the run
    is reported as short instead of being reused as finished (or resumed again and again) later."""
    folder = tmp_path / "short"
    overrides = [
        f"data.path={synthetic_raw_root}",
        f"data.split={synthetic_raw_root / 'splits'}",
        "data.synthetic.kind=",
        "data.height=64",
        "data.width=192",
        "train.batch_size=8",
        "train.epochs=1",
        "train.max_steps=5",
        "train.device=cpu",
        "train.num_workers=0",
        "output.tensorboard=false",
        "val.max_batches=1",
        "eval.after_training=false",
        f"output.dir={folder}",
    ]
    with pytest.raises(ValueError, match=r"training ended after 2 of 5 steps: train.epochs \(1\) is the limit"):
        train_or_resume("short", CONFIGS_DIR / "quickstart.yaml", overrides, folder, 5, progress=False)


# --------------------------------------------------------------------------------------------- end to end
def test_two_configs_two_seeds_end_to_end(synthetic_raw_root, tmp_path, capsys):
    """quickstart and quickstart at a 10x learning rate, seeds 0 and 1, one step each on the session's tiny
    synthetic data. The table's means are the means of the per-seed values, each per-seed value is the mean of
    its per-image values, and the pair's interval is the bootstrap of those per-image values. A second call
    reuses the finished runs; a longer one resumes them."""
    out = tmp_path / "cmp"
    common = [
        "--out",
        str(out),
        "--device",
        "cpu",
        "--no_progress",
        f"data.path={synthetic_raw_root}",
        f"data.split={synthetic_raw_root / 'splits'}",
        f"eval.split={synthetic_raw_root / 'splits'}",
        "data.synthetic.kind=",
        "data.height=64",
        "data.width=192",
        "train.batch_size=2",
        "train.num_workers=0",
        "output.tensorboard=false",
        "val.max_batches=1",
        "eval.after_training=false",
    ]
    pair_args = ["--configs", "quickstart", "quickstart:train.lr=1e-3", "--seeds", "0,1", *common]
    assert main([*pair_args, "--steps", "1"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("] done: 1 steps, Abs Rel") == 4
    report = json.loads((out / "results.json").read_text())
    for label in ("quickstart", "quickstart:train.lr=1e-3"):
        entry = report["configs"][label]
        assert entry["seeds"] == [0, 1] and entry["steps"] == [1, 1]
        for name in METRIC_NAMES:
            per_seed = [report["runs"][label][s]["metrics"][name] for s in ("0", "1")]
            assert entry["per_seed"][name] == per_seed
            assert entry["mean"][name] == pytest.approx(np.mean(per_seed), abs=1e-12)
            assert entry["std"][name] == pytest.approx(np.std(per_seed, ddof=1), abs=1e-12)
            for s in ("0", "1"):
                run = report["runs"][label][s]
                assert len(run["per_image"][name]) == run["metrics"]["n_images"] == N_TEST_LINES
                assert run["metrics"][name] == pytest.approx(np.mean(run["per_image"][name]), abs=1e-12)
        assert 0 <= entry["mean"]["at_min_depth"] <= 1 and entry["mean"]["median_scale"] > 0
    # the two seeds trained different networks, the two configs too
    assert report["configs"]["quickstart"]["std"]["abs_rel"] > 0
    (pair,) = report["pairs"]
    a = np.array([report["runs"]["quickstart"][s]["per_image"]["abs_rel"] for s in ("0", "1")])
    b = np.array([report["runs"]["quickstart:train.lr=1e-3"][s]["per_image"]["abs_rel"] for s in ("0", "1")])
    assert pair["difference"]["abs_rel"] == paired_bootstrap(a, b)
    assert pair["difference"]["abs_rel"]["mean"] == pytest.approx(
        np.mean(report["configs"]["quickstart:train.lr=1e-3"]["per_seed"]["abs_rel"])
        - np.mean(report["configs"]["quickstart"]["per_seed"]["abs_rel"]),
        abs=1e-12,
    )
    markdown = (out / "results.md").read_text()
    assert markdown.startswith("# Comparison over seeds") and "| `quickstart:train.lr=1e-3` | 0,1 | 1 |" in markdown
    assert (out / "seeds.png").is_file()
    assert main([*pair_args, "--steps", "1"]) == 0
    assert capsys.readouterr().out.count("reusing") == 4
    assert json.loads((out / "results.json").read_text())["runs"] == report["runs"]  # the stored evaluations
    assert main(["--configs", "quickstart", "--seeds", "0", *common, "--steps", "2"]) == 0
    printed = capsys.readouterr().out
    assert "(resuming step_00000001.pt)" in printed and "] done: 2 steps" in printed
    # --report_only trains nothing: seed 2 was never run, and the second config's seed 1 is removed, so the
    # pair is taken over seed 0 alone and both gaps are listed
    shutil.rmtree(run_folder(out, "quickstart:train.lr=1e-3", 1))
    assert main([*pair_args[:4], "0,1,2", *common, "--steps", "1", "--report_only"]) == 0
    printed = capsys.readouterr().out
    assert "training into" not in printed and printed.count("not finished under") == 3
    partial = json.loads((out / "results.json").read_text())
    assert partial["missing"] == [
        "quickstart seed 2",
        "quickstart:train.lr=1e-3 seed 1",
        "quickstart:train.lr=1e-3 seed 2",
    ]
    assert partial["configs"]["quickstart"]["seeds"] == [0, 1]  # seed 0 now has 2 steps (>= 1): finished
    assert partial["configs"]["quickstart:train.lr=1e-3"]["seeds"] == [0]
    assert partial["runs"]["quickstart:train.lr=1e-3"]["0"] == report["runs"]["quickstart:train.lr=1e-3"]["0"]
    assert partial["runs"]["quickstart"]["1"] == report["runs"]["quickstart"]["1"]
    (pair,) = partial["pairs"]
    assert pair["seeds"] == [0]
    assert "Not finished yet (left out above): `quickstart seed 2`" in (out / "results.md").read_text()
    assert main(["--configs", "zhou", "--seeds", "0", "--out", str(tmp_path / "empty"), "--report_only"]) == 1
    assert "error: no finished run under" in capsys.readouterr().err
