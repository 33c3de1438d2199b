"""``pretrained: imagenet``: torchvision's cache, a download on first use (from a loopback server standing in for
torchvision's), a one-line error offline; the paper-row configs start both encoders from it."""

from __future__ import annotations

import http.server
import threading
import time
from pathlib import Path

import pytest
import torch

from plgin_train.config import load_config
from plgin_train.model import build_model
from plgin_train.networks import resnet_encoder
from plgin_train.networks.resnet_encoder import OFFLINE_ENV, ResnetEncoder, imagenet_weights_file

REPO = Path(__file__).resolve().parents[2]


def test_monodepth2_config_starts_both_encoders_from_the_cache(imagenet_cache: Path) -> None:
    """monodepth2.yaml resolves to pretrained: imagenet; every encoder tensor equals the cached file's, the pose
    encoder's 6-channel conv1 being the file's kernel tiled twice and halved (monodepth2's adaptation)."""
    state = torch.load(imagenet_cache, weights_only=True)
    cfg = load_config(REPO / "configs" / "monodepth2.yaml")
    assert cfg.model.depth["pretrained"] == "imagenet" and cfg.model.pose["pretrained"] == "imagenet"
    model = build_model(cfg)
    depth_encoder, pose_encoder = model.depth_net.encoder.state_dict(), model.pose_net.encoder.state_dict()
    for key, value in depth_encoder.items():
        assert torch.equal(value, state[key]), key
    assert torch.equal(pose_encoder["conv1.weight"], torch.cat([state["conv1.weight"]] * 2, dim=1) / 2)
    for key in ("bn1.running_mean", "layer1.0.conv1.weight", "layer4.1.bn2.bias"):
        assert torch.equal(pose_encoder[key], state[key]), key


@pytest.mark.parametrize(
    "name",
    [
        "monodepth2_wcl",
        "monodepth2_416x128",
        "monodepth2_odom_wcl",
        "ablation/wcl_lambda0.5",
        "quickstart",
        "zhou",
        "vid2depth",
        "gordon",
    ],
)
def test_rows_start_from_what_their_reference_starts_from(name: str) -> None:
    """monodepth2 and the rows on it: ImageNet (monodepth2's default); the quickstart: from scratch (offline);
    Zhou et al., vid2depth, Gordon et al.: from scratch, as their training code."""
    cfg = load_config(REPO / "configs" / f"{name}.yaml")
    expected = "imagenet" if name.startswith(("monodepth2", "ablation")) else None
    assert cfg.model.depth.get("pretrained") == expected
    assert cfg.model.pose.get("pretrained") == expected


def test_offline_without_a_cached_file_fails_in_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    cache = tmp_path / "hub" / "checkpoints"
    start = time.perf_counter()
    with pytest.raises(FileNotFoundError) as raised:
        ResnetEncoder(18, pretrained="imagenet")
    message = str(raised.value)
    assert "\n" not in message and OFFLINE_ENV in message
    assert (
        f"put resnet18-f37072fd.pth (from https://download.pytorch.org/models/resnet18-f37072fd.pth) into {cache}"
        in message
    )
    assert time.perf_counter() - start < 5.0


class _Weights(http.server.BaseHTTPRequestHandler):
    """Serves one file's bytes at any path (the stand-in for torchvision's download server)."""

    body = b""
    requests: list[str] = []

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        type(self).requests.append(self.path)
        self.send_response(200)
        self.send_header("Content-Length", str(len(self.body)))
        self.end_headers()
        self.wfile.write(self.body)

    def log_message(self, *args: object) -> None:
        pass


def test_first_use_downloads_into_the_cache_then_reads_it(
    tmp_path: Path, imagenet_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With network (a loopback server) and an empty cache the file is downloaded into
    $TORCH_HOME/hub/checkpoints under torchvision's name and loaded; the second use reads the cache only."""
    _Weights.body, _Weights.requests = imagenet_cache.read_bytes(), []
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Weights)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/models/resnet18-f37072fd.pth"
        monkeypatch.setattr(resnet_encoder, "imagenet_checkpoint_url", lambda num_layers: url)
        monkeypatch.setenv("TORCH_HOME", str(tmp_path))
        monkeypatch.delenv(OFFLINE_ENV)
        encoder = ResnetEncoder(18, pretrained="imagenet")
        cached = tmp_path / "hub" / "checkpoints" / "resnet18-f37072fd.pth"
        assert cached.read_bytes() == imagenet_cache.read_bytes()
        assert torch.equal(encoder.conv1.weight, torch.load(imagenet_cache, weights_only=True)["conv1.weight"])
        assert _Weights.requests == ["/models/resnet18-f37072fd.pth"]
        assert imagenet_weights_file(18, progress=False) == cached
        assert len(_Weights.requests) == 1
    finally:
        server.shutdown()
        server.server_close()


def test_unreachable_server_fails_in_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A connection refused (nothing listens on the port) is one line naming the cache folder, within seconds."""
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    monkeypatch.setattr(
        resnet_encoder, "imagenet_checkpoint_url", lambda n: f"http://127.0.0.1:{port}/resnet18-f37072fd.pth"
    )
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.delenv(OFFLINE_ENV)
    start = time.perf_counter()
    with pytest.raises(
        FileNotFoundError, match="could not be downloaded .*refused.*put resnet18-f37072fd.pth"
    ) as raised:
        imagenet_weights_file(18, progress=False)
    assert "\n" not in str(raised.value) and str(tmp_path / "hub" / "checkpoints") in str(raised.value)
    assert time.perf_counter() - start < 10.0
    assert not list((tmp_path / "hub" / "checkpoints").glob("*.pth"))
