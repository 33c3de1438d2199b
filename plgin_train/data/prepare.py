"""Convert KITTI images to JPEG and/or write a resized cache, safely and resumably.

``python -m plgin_train.data.prepare --data_path DIR --jpeg [--quality 92] [--delete_png] [--jobs N]``
``python -m plgin_train.data.prepare --data_path DIR --resize 640x192 [--jpeg] [--jobs N]``

The colour images are found in both layouts: raw ``<date>/<drive>_sync/image_0{2,3}/data/*.png`` and odometry
``sequences/NN/image_{2,3}/*.png`` (the greyscale cameras and the Velodyne scans are left alone: ground truth
is always computed from the original scans).

* ``--jpeg`` alone writes ``<frame>.jpg`` next to each ``<frame>.png`` (monodepth2's recommended format:
  quality 92, 4:2:0 chroma subsampling, as its ImageMagick command); train with ``data.png=false``.
* ``--resize WxH`` writes copies at that size into ``DIR/resized/WxH/`` (the same relative paths; PNG, or JPEG
  with ``--jpeg``), resized with the dataset's own antialiased bilinear resize, so the cached image is what
  the dataset would compute at load time, up to 8-bit rounding. Its manifest ``prepare.json`` records the
  format and the original size of every image folder (the odometry intrinsics refer to it), and says
  ``complete`` only once every image is written: the datasets then read the cache whenever the training
  size is WxH (``data.use_resized``, default true), whatever ``data.png`` says.

Every output is written to a temporary name, decoded and checked for its size, then renamed into place, so
an interrupted run leaves no broken file and a rerun skips what exists. ``--delete_png`` removes a PNG only
after its JPEG passed that check (in-place conversion only: a resized cache does not replace the originals).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from plgin_train.data import augment
from plgin_train.data.kitti import RESIZED_DIR, RESIZED_MANIFEST, read_image

#: Colour image folders of the raw and odometry layouts, relative to the dataset root.
IMAGE_GLOBS = ("*/*_sync/image_02/data", "*/*_sync/image_03/data", "sequences/*/image_2", "sequences/*/image_3")
#: monodepth2's ImageMagick conversion: ``-quality 92 -sampling-factor 2x2,1x1,1x1`` (4:2:0).
JPEG_SUBSAMPLING = 2


class PrepareError(ValueError):
    """Bad arguments or a dataset this tool cannot prepare (the message names the path)."""


@dataclass(frozen=True)
class Task:
    """One output image: its source, its destination and the size it must decode to, (width, height)."""

    source: Path
    target: Path
    size: tuple[int, int] | None  # None: the source's own size
    delete_source: bool


def find_image_folders(root: Path) -> list[Path]:
    """The colour image folders under ``root`` (raw and odometry layouts), sorted."""
    return sorted({folder for pattern in IMAGE_GLOBS for folder in root.glob(pattern) if folder.is_dir()})


def source_images(folder: Path) -> list[Path]:
    """The images of a folder by frame, preferring the PNG where a frame has both a PNG and a JPEG."""
    by_stem: dict[str, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.suffix in (".png", ".jpg") and ".tmp" not in path.name:
            if path.stem not in by_stem or path.suffix == ".png":
                by_stem[path.stem] = path
    return [by_stem[stem] for stem in sorted(by_stem)]


def write_image(task: Task, quality: int) -> bool:
    """Write one output (atomically, verified); returns False when it already existed (then only a requested
    deletion of the source happens, after the existing output was verified)."""
    done = task.target.exists()
    if not done:
        image = read_image(task.source)
        if task.size is not None:
            image = augment.resize_image(image, task.size[1], task.size[0])
        array = (image.permute(1, 2, 0).numpy() * 255.0).round().clip(0, 255).astype(np.uint8)
        task.target.parent.mkdir(parents=True, exist_ok=True)
        temporary = task.target.with_name(f"{task.target.stem}.tmp{task.target.suffix}")
        try:
            if task.target.suffix == ".jpg":
                Image.fromarray(array).save(temporary, "JPEG", quality=quality, subsampling=JPEG_SUBSAMPLING)
            else:
                Image.fromarray(array).save(temporary, "PNG")
            _verify(temporary, (array.shape[1], array.shape[0]))
        except BaseException:
            temporary.unlink(missing_ok=True)
            raise
        os.replace(temporary, task.target)
    if task.delete_source:
        if done:
            with Image.open(task.source) as source:
                _verify(task.target, source.size)
        task.source.unlink()
    return not done


def _verify(path: Path, size: tuple[int, int]) -> None:
    try:
        with Image.open(path) as image:
            image.load()
            found = image.size
    except (OSError, ValueError, SyntaxError) as error:
        raise PrepareError(f"{path} does not decode after writing it: {error}") from None
    if found != size:
        raise PrepareError(f"{path} decodes to {found[0]}x{found[1]}, expected {size[0]}x{size[1]}")


def parse_size(text: str) -> tuple[int, int]:
    """``"640x192"`` -> (640, 192)."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise PrepareError(f"--resize {text!r}: expected WIDTHxHEIGHT, e.g. 640x192") from None
    if width <= 0 or height <= 0:
        raise PrepareError(f"--resize {text!r}: width and height must be positive")
    return width, height


def prepare(
    data_path: str | Path,
    jpeg: bool = False,
    resize: tuple[int, int] | None = None,
    quality: int = 92,
    delete_png: bool = False,
    jobs: int = 4,
    progress: bool = True,
) -> dict[str, int]:
    """Convert and/or resize every colour image under ``data_path`` (see the module docstring).

    Args:
        resize: (width, height) of a resized cache, or None for in-place JPEG conversion.

    Returns:
        ``{"images", "written", "skipped", "deleted"}`` counts.

    Raises:
        PrepareError: bad arguments, no images found, or an output that does not decode.
    """
    root = Path(data_path).expanduser()
    if not jpeg and resize is None:
        raise PrepareError("nothing to do: pass --jpeg and/or --resize WxH")
    if delete_png and (resize is not None or not jpeg):
        raise PrepareError("--delete_png needs in-place --jpeg conversion (a resized cache does not replace the PNGs)")
    if not 1 <= quality <= 100:
        raise PrepareError(f"--quality {quality}: expected 1..100")
    folders = find_image_folders(root)
    if not folders:
        raise PrepareError(
            f"no KITTI image folders under {root} (expected <date>/<drive>_sync/image_02/data/ "
            "or sequences/NN/image_2/)"
        )
    ext = ".jpg" if jpeg else ".png"
    cache = root / RESIZED_DIR / f"{resize[0]}x{resize[1]}" if resize is not None else None
    tasks: list[Task] = []
    original_sizes: dict[str, list[int]] = {}
    for folder in folders:
        relative = folder.relative_to(root)
        sources = source_images(folder)
        if cache is None:
            tasks += [Task(p, p.with_suffix(".jpg"), None, delete_png) for p in sources if p.suffix == ".png"]
        elif sources:
            with Image.open(sources[0]) as first:
                original_sizes[relative.as_posix()] = [first.height, first.width]
            tasks += [Task(p, cache / relative / (p.stem + ext), resize, False) for p in sources]
    if cache is not None:
        _check_manifest(cache, ext)
        _write_manifest(cache, resize, ext, original_sizes, complete=False)
    written = skipped = 0
    with (
        ThreadPoolExecutor(max_workers=jobs) as pool,
        tqdm(total=len(tasks), unit="img", disable=not progress, desc="prepare") as bar,
    ):
        for fresh in pool.map(lambda task: write_image(task, quality), tasks):
            written += fresh
            skipped += not fresh
            bar.update()
    if cache is not None:
        _write_manifest(cache, resize, ext, original_sizes, complete=True)
    deleted = sum(t.delete_source for t in tasks)
    return {"images": len(tasks), "written": written, "skipped": skipped, "deleted": deleted}


def _check_manifest(cache: Path, ext: str) -> None:
    manifest = cache / RESIZED_MANIFEST
    if manifest.is_file():
        found = json.loads(manifest.read_text()).get("ext")
        if found != ext:
            raise PrepareError(
                f"{cache} holds a {found} cache; delete it, or pass {'--jpeg' if found == '.jpg' else 'no --jpeg'}"
            )


def _write_manifest(
    cache: Path, size: tuple[int, int], ext: str, original_sizes: dict[str, list[int]], complete: bool
) -> None:
    cache.mkdir(parents=True, exist_ok=True)
    data = {"width": size[0], "height": size[1], "ext": ext, "complete": complete, "original_sizes": original_sizes}
    temporary = cache / f"{RESIZED_MANIFEST}.tmp"
    temporary.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(temporary, cache / RESIZED_MANIFEST)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point; returns the exit status (2 with a one-line error on bad input)."""
    parser = argparse.ArgumentParser(prog="plgin-train prepare", description=__doc__.split("\n")[0])
    parser.add_argument("--data_path", required=True, type=Path, help="KITTI raw or odometry root")
    parser.add_argument("--jpeg", action="store_true", help="write JPEG (in place, or into the resized cache)")
    parser.add_argument("--quality", type=int, default=92, help="JPEG quality (monodepth2: 92)")
    parser.add_argument("--resize", default=None, metavar="WxH", help="write a resized cache, e.g. 640x192")
    parser.add_argument("--delete_png", action="store_true", help="remove each PNG once its JPEG is verified")
    parser.add_argument("--jobs", type=int, default=4, help="parallel conversions")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        size = parse_size(args.resize) if args.resize else None
        counts = prepare(
            args.data_path, args.jpeg, size, args.quality, args.delete_png, max(args.jobs, 1), not args.no_progress
        )
    except (PrepareError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    where = f"{args.data_path / RESIZED_DIR / args.resize}" if size else "next to the PNGs"
    print(
        f"{counts['images']} images: {counts['written']} written, {counts['skipped']} already there, "
        f"{counts['deleted']} PNGs deleted; output {where}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
