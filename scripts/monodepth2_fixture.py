"""Record monodepth2's own training steps as numbers, for ``tests/test_monodepth2_equivalence.py``.

The project's ``monodepth2.yaml`` model (ResNet18 depth and pose networks, from scratch) is built at 64 x 192 in
float64 from a fixed seed and its weights are copied into monodepth2's own networks (``networks/``). Both then
train on one fixed batch of 2 samples (smooth random images, frames [0, -1, 1], monodepth2's normalised K) for
``STEPS`` Adam steps (lr 1e-4): monodepth2 through its ``Trainer.process_batch`` (``predict_poses``,
``generate_images_pred``, ``compute_losses``), the project through its model and loss entries. The global RNG is
seeded before every step, so both draw the same tie-break noise. Two things are set in monodepth2's run to
reproduce the torch it published with (0.4.1): ``grid_sample`` samples with ``align_corners=True`` (the
behaviour of its call before torch 1.3), and the default dtype is float64, so that its own tensors (pose
matrices, tie-break noise) are float64 like the project's.

Run with a checkout of nianticlabs/monodepth2 outside this project (nothing of it is copied here)::

    python scripts/monodepth2_fixture.py --monodepth2 /tmp/md2 --out tests/fixtures/monodepth2_steps.json

It prints the per-step totals of both and writes monodepth2's totals and parameter checksums (per network after
each step: the sum of the parameters and the sum of their absolute displacement from the initialisation) to
``--out``. Optional imports monodepth2's modules need but these steps do not (tensorboardX, IPython, skimage)
are replaced by empty modules when they are not installed.
"""

from __future__ import annotations

import argparse
import json
import sys
import types
from contextlib import contextmanager
from pathlib import Path

import torch
import torch.nn.functional as F

from plgin_train.config import load_config
from plgin_train.losses import build_loss
from plgin_train.model import build_model

HEIGHT, WIDTH, BATCH, STEPS, SEED = 64, 192, 2, 3, 0
FRAME_IDS = (0, -1, 1)
SCALES = (0, 1, 2, 3)
LR = 1e-4
#: monodepth2's normalised intrinsics (kitti_dataset.py), times the image size.
NORMALISED_K = ((0.58, 0.0, 0.5), (0.0, 1.92, 0.5))


def project_model() -> tuple[torch.nn.Module, list, set]:
    """The ``monodepth2.yaml`` model at 64 x 192 in float64 (seeded) and its loss entries."""
    # from the seeded initialisation the fixture was recorded with (not the config's ImageNet weights)
    cfg = load_config(
        "monodepth2",
        [f"data.height={HEIGHT}", f"data.width={WIDTH}", "model.depth.pretrained=null", "model.pose.pretrained=null"],
    )
    torch.manual_seed(SEED)
    model = build_model(cfg).double()
    losses = [
        build_loss(entry, f"losses.{i}", frame_ids=cfg.data.frame_ids).double() for i, entry in enumerate(cfg.losses)
    ]
    needs = set().union(*(loss.needs for loss in losses))
    return model, losses, needs


def fixed_batch() -> dict:
    """Smooth random images (bilinear from 8 x 24 plus a little pixel noise), their area pyramid, K per scale."""
    generator = torch.Generator().manual_seed(SEED + 1)
    batch: dict = {}
    for f in FRAME_IDS:
        coarse = torch.rand(BATCH, 3, 8, 24, generator=generator, dtype=torch.float64)
        image = F.interpolate(coarse, (HEIGHT, WIDTH), mode="bilinear", align_corners=False)
        image = (0.9 * image + 0.1 * torch.rand(image.shape, generator=generator, dtype=torch.float64)).clamp(0, 1)
        for s in SCALES:
            scaled = image if s == 0 else F.interpolate(image, (HEIGHT >> s, WIDTH >> s), mode="area")
            batch[("color", f, s)] = scaled
            batch[("color_aug", f, s)] = scaled
    for s in SCALES:
        K = torch.eye(4, dtype=torch.float64)
        K[0, :3] = torch.tensor(NORMALISED_K[0], dtype=torch.float64) * (WIDTH >> s)
        K[1, :3] = torch.tensor(NORMALISED_K[1], dtype=torch.float64) * (HEIGHT >> s)
        batch[("K", s)] = K.expand(BATCH, 4, 4).clone()
        batch[("inv_K", s)] = torch.linalg.inv(batch[("K", s)])
    return batch


def checksums(
    networks: dict[str, list[torch.Tensor]], initial: dict[str, list[torch.Tensor]]
) -> dict[str, list[float]]:
    """Per network: ``[sum of the parameters, sum of |parameter - initial|]``."""
    return {
        name: [
            float(sum(p.detach().sum() for p in params)),
            float(sum((p.detach() - p0).abs().sum() for p, p0 in zip(params, initial[name]))),
        ]
        for name, params in networks.items()
    }


def project_networks(model) -> dict[str, list[torch.Tensor]]:
    return {"depth": list(model.depth_net.parameters()), "pose": list(model.pose_net.parameters())}


def run_project(steps: int = STEPS) -> list[dict]:
    """The project's steps: per step the total before the update and the checksums after it."""
    model, losses, needs = project_model()
    batch = fixed_batch()
    model.train()
    optimizer = torch.optim.Adam(model.parameters(), lr=LR)
    initial = {k: [p.detach().clone() for p in v] for k, v in project_networks(model).items()}
    records = []
    for step in range(steps):
        torch.manual_seed(1000 + step)
        outputs = model(batch, needs)
        total = sum(value for loss in losses for key, value in loss(batch, outputs).items() if not key.startswith("_"))
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        records.append({"loss": float(total.detach()), "checksums": checksums(project_networks(model), initial)})
    return records


# ------------------------------------------------------------------------------------------ monodepth2's side


def _import_monodepth2(path: Path):
    for name in ("tensorboardX", "IPython", "skimage", "skimage.transform"):
        try:
            __import__(name)
        except ImportError:
            module = types.ModuleType(name)
            module.SummaryWriter = object  # type: ignore[attr-defined]
            module.embed = lambda *a, **k: None  # type: ignore[attr-defined]
            sys.modules[name] = module
    sys.path.insert(0, str(path))
    import layers  # noqa: E402  (monodepth2's modules, from --monodepth2)
    import networks  # noqa: E402
    import trainer  # noqa: E402

    return layers, networks, trainer


@contextmanager
def torch_041_behaviour():
    """grid_sample with align_corners=True (its only behaviour before torch 1.3), and float64 as the default
    dtype, so that monodepth2's own tensors (the pose matrices, the tie-break noise) are float64 like the rest."""
    grid_sample, dtype = F.grid_sample, torch.get_default_dtype()

    def old_grid_sample(*args, **kwargs):
        kwargs["align_corners"] = True
        return grid_sample(*args, **kwargs)

    F.grid_sample = old_grid_sample
    torch.set_default_dtype(torch.float64)
    try:
        yield
    finally:
        F.grid_sample = grid_sample
        torch.set_default_dtype(dtype)


def _copy(source: torch.nn.Module, targets: list[torch.nn.Module]) -> None:
    """Copy ``source``'s parameters and buffers into ``targets`` in order (shapes checked; torchvision's unused
    ``fc`` skipped)."""
    theirs = [(n, p) for t in targets for n, p in t.named_parameters() if ".fc." not in f".{n}"]
    mine = list(source.named_parameters())
    assert len(mine) == len(theirs), (len(mine), len(theirs))
    with torch.no_grad():
        for (n1, p1), (n2, p2) in zip(mine, theirs):
            if p1.shape == p2.shape:
                p2.copy_(p1)
            else:  # the pose head predicts 2 frames in monodepth2, of which the first is used
                assert p1.shape[0] * 2 == p2.shape[0] and p1.shape[1:] == p2.shape[1:], (n1, n2)
                p2[: p1.shape[0]].copy_(p1)
        buffers = [b for t in targets for b in t.buffers()]
        for b1, b2 in zip(source.buffers(), buffers, strict=True):
            b2.copy_(b1)


def run_monodepth2(path: Path, steps: int = STEPS) -> list[dict]:
    layers, networks, trainer = _import_monodepth2(path)
    model, _, _ = project_model()
    enc = networks.ResnetEncoder(18, False)
    dec = networks.DepthDecoder(enc.num_ch_enc, list(SCALES))
    pose_enc = networks.ResnetEncoder(18, False, num_input_images=2)
    pose_dec = networks.PoseDecoder(pose_enc.num_ch_enc, num_input_features=1, num_frames_to_predict_for=2)
    for module in (enc, dec, pose_enc, pose_dec):
        module.double()

    _copy(model.depth_net.encoder, [enc])
    depth_params = dict(dec.named_parameters())
    with torch.no_grad():
        for name, p in model.depth_net.decoder.named_parameters():
            depth_params[_md2_decoder_key(name)].copy_(p)
    _copy(model.pose_net.encoder, [pose_enc])
    _copy(model.pose_net.decoder, [pose_dec])

    opt = types.SimpleNamespace(
        frame_ids=list(FRAME_IDS),
        scales=list(SCALES),
        height=HEIGHT,
        width=WIDTH,
        min_depth=0.1,
        max_depth=100.0,
        v1_multiscale=False,
        pose_model_type="separate_resnet",
        disable_automasking=False,
        predictive_mask=False,
        avg_reprojection=False,
        no_ssim=False,
        disparity_smoothness=1e-3,
        batch_size=BATCH,
        use_stereo=False,
    )
    methods = ("process_batch", "predict_poses", "generate_images_pred", "compute_reprojection_loss", "compute_losses")
    Harness = type("Harness", (), {name: getattr(trainer.Trainer, name) for name in methods})
    harness = Harness()
    harness.opt, harness.device = opt, torch.device("cpu")
    harness.models = {"encoder": enc, "depth": dec, "pose_encoder": pose_enc, "pose": pose_dec}
    harness.num_scales, harness.num_pose_frames, harness.use_pose_net = len(SCALES), 2, True
    harness.ssim = layers.SSIM().double()
    harness.backproject_depth = {0: layers.BackprojectDepth(BATCH, HEIGHT, WIDTH).double()}
    harness.project_3d = {0: layers.Project3D(BATCH, HEIGHT, WIDTH).double()}
    parameters = [p for m in harness.models.values() for p in m.parameters()]
    optimizer = torch.optim.Adam(parameters, lr=LR)
    for m in harness.models.values():
        m.train()

    def md2_networks():
        depth = [p for n, p in enc.named_parameters() if not n.startswith("encoder.fc.")]
        depth += [depth_params[_md2_decoder_key(n)] for n, _ in model.depth_net.decoder.named_parameters()]
        pose = [p for n, p in pose_enc.named_parameters() if not n.startswith("encoder.fc.")]
        head = dict(pose_dec.named_parameters())
        pose += [head[n][:6] if n.startswith("net.3") else head[n] for n in head]
        return {"depth": depth, "pose": pose}

    initial = {k: [p.detach().clone() for p in v] for k, v in md2_networks().items()}
    records = []
    for step in range(steps):
        torch.manual_seed(1000 + step)
        inputs = fixed_batch()
        with torch_041_behaviour():
            _, losses = harness.process_batch(inputs)
        optimizer.zero_grad()
        losses["loss"].backward()
        optimizer.step()
        records.append({"loss": float(losses["loss"].detach()), "checksums": checksums(md2_networks(), initial)})
    return records


def _md2_decoder_key(name: str) -> str:
    """monodepth2 ``DepthDecoder`` parameter name of the project's decoder parameter ``name``.

    monodepth2's ``decoder`` list holds upconv (4, 0), (4, 1), (3, 0), ..., (0, 1), then dispconv 0..3, each a
    ``ConvBlock`` (``.conv.conv``) or a ``Conv3x3`` (``.conv``)."""
    parts = name.split(".")
    kind, index, leaf = parts[0], int(parts[1]), parts[-1]
    if kind == "pre_upsample":
        return f"decoder.{2 * (4 - index)}.conv.conv.{leaf}"
    if kind == "post_upsample":
        return f"decoder.{2 * (4 - index) + 1}.conv.conv.{leaf}"
    if kind == "disp_heads":
        return f"decoder.{10 + index}.conv.{leaf}"
    raise KeyError(name)


def _commit(path: Path) -> str:
    """The checkout's commit, or "unknown" when it is not a git work tree."""
    import subprocess

    result = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True)
    return result.stdout.strip() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--monodepth2", type=Path, required=True, help="checkout of nianticlabs/monodepth2")
    parser.add_argument("--out", type=Path, default=None, help="JSON file for the fixture")
    parser.add_argument("--steps", type=int, default=STEPS)
    args = parser.parse_args()
    torch.set_num_threads(1)
    theirs = run_monodepth2(args.monodepth2, args.steps)
    mine = run_project(args.steps)
    for step, (a, b) in enumerate(zip(theirs, mine)):
        print(
            f"step {step}: monodepth2 {a['loss']:.15e} project {b['loss']:.15e} "
            f"rel {abs(a['loss'] - b['loss']) / a['loss']:.2e}"
        )
        for name in a["checksums"]:
            print(f"  {name}: {a['checksums'][name]} / {b['checksums'][name]}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        fixture = {
            "command": "python scripts/monodepth2_fixture.py --monodepth2 <checkout of nianticlabs/monodepth2> "
            f"--out {args.out}",
            "monodepth2_commit": _commit(args.monodepth2),
            "torch": torch.__version__,
            "steps": theirs,
        }
        args.out.write_text(json.dumps(fixture, indent=1) + "\n")


if __name__ == "__main__":
    main()
