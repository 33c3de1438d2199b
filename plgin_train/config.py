"""Typed configuration: dataclass defaults, YAML overrides with ``base:`` inheritance, dotted CLI overrides.

Every key has one commented default below; a YAML file only overrides. Loading order:

1. ``base: other.yaml`` (path relative to the file, chains allowed) is loaded first and the file's keys are
   deep-merged on top (mappings merge, lists and scalars replace).
2. ``add_losses: [...]`` appends entries to the inherited ``losses`` list; ``remove_losses: [name, ...]``
   drops inherited entries by name (so ``monodepth2_wcl.yaml`` is ``monodepth2.yaml`` plus one entry).
3. Command-line overrides ``dotted.key=value`` (value parsed as a YAML scalar or list):
   ``train.lr=2e-4 data.frame_ids=[0,-2,-1,1,2] losses.0.weight=0.5 model.depth.num_layers=50``.
4. Validation: unknown keys fail with the dotted path and the closest valid key, wrong types fail with the
   expected type, sizes, counts, rates and steps outside their range (``train.batch_size=0``, a NaN
   learning rate) fail naming the key and the range, unknown registry names list the registered names,
   and registry entries (networks, losses) are checked against the keyword parameters of the registered class.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import yaml

from plgin_train.registry import DATASETS, LOSSES, NETWORKS, ConfigError, Registry, import_modules, unknown_message
from plgin_train.resources import CONFIGS_DIR, available_configs, find_config


@dataclass
class SyntheticConfig:
    kind: str = ""  # "raw" or "odom": generate synthetic KITTI-format data into data.path when it is absent; "" = never
    height: int = 192  # rendered image height of the 2011_09_26 drives (other dates: KITTI's sizes scaled alike)
    width: int = 640  # rendered image width of the 2011_09_26 drives (the dataset resizes to data.width)
    drives: int = 3  # drives (raw) or sequences (odom); the last test_drives of them are the test split
    frames: int = 60  # frames per drive
    seed: int = 0  # scene and trajectory seed
    dates: int = 2  # recording dates (1-5), each with its own image size and calibration (KITTI's mix); 1 = one size
    test_drives: int = 1  # the last drives (raw) or sequences (odom) form the test split
    moving_cars: int = 0  # cars per drive driving along the street (masks in synthetic_gt); 0 = static street
    exposure: float = 0.0  # per-frame image gain amplitude in [0, 0.5] (gain 1 +- exposure, images only); 0 = off


@dataclass
class DataConfig:
    dataset: str = "kitti_raw"  # registered dataset: kitti_raw | kitti_odom
    path: str = "data/kitti_raw"  # dataset root (KITTI raw: the folder holding the date folders)
    split: str = "eigen_zhou"  # split name under splits/ or a folder holding train/val/test_files.txt
    height: int = 192  # training image height (a multiple of 32 for the ResNet networks)
    width: int = 640  # training image width
    frame_ids: list[int] = field(default_factory=lambda: [0, -1, 1])  # target first, then source offsets
    png: bool = False  # images are .png (True) or .jpg (monodepth2's JPEG-converted KITTI, False)
    use_resized: bool = True  # read <path>/resized/<width>x<height>/ when complete (plgin_train.data.prepare --resize)
    color_jitter: bool = True  # colour augmentation in jitter_style (training only)
    jitter_style: str = "monodepth2"  # monodepth2 (b/c/s 0.8-1.2, hue 0.1, p 0.5) | vid2depth | gordon
    flip: bool = True  # horizontal flip with p = 0.5, principal point mirrored (training only)
    scale_crop: float = 0.0  # Zhou et al.'s random scale in [1, 1 + scale_crop] then crop back; 0 = off
    scale_crop_draw: str = (
        "batch"  # one scale-crop draw per batch (Zhou et al.'s data_loader) | sample (vid2depth's reader)
    )
    intrinsics_convention: str = (
        "monodepth2"  # K scaling on resize/flip: monodepth2 (plain multiply) | pixel_centre (exact)
    )
    gt_depth_source: str = "camera_z"  # Velodyne GT for validation/test: camera_z (geometric) | lidar_x (legacy Eigen)
    gt_rounding: str = "round"  # pixel rounding of projected Velodyne points: round | monodepth2 (round - 1)
    synthetic: SyntheticConfig = field(default_factory=SyntheticConfig)  # auto-generated synthetic data


@dataclass
class ModelConfig:
    depth: dict = field(default_factory=lambda: {"name": "resnet_depth", "num_layers": 18})  # depth network entry
    pose: dict = field(default_factory=lambda: {"name": "resnet_pose", "num_layers": 18})  # pose network entry
    scales: list[int] = field(default_factory=lambda: [0, 1, 2, 3])  # output scales (1/2^s of the input)
    reverse_pose: str = (
        "invert"  # T_{f->0} when a loss needs both directions: invert (T_{0->f}^-1) | network (second pass)
    )


@dataclass
class TrainConfig:
    batch_size: int = 12  # per process; the effective batch under DDP is batch_size x world size
    epochs: int = 20  # number of epochs
    max_steps: int = 0  # stop after this many optimizer steps in total; 0 = no limit
    lr: float = 1e-4  # Adam learning rate
    betas: list[float] = field(default_factory=lambda: [0.9, 0.999])  # Adam betas
    weight_decay: float = 0.0  # Adam weight decay
    scheduler_step: int = 15  # StepLR step size in epochs (stepped after each epoch's optimizer steps); 0 = constant
    scheduler_gamma: float = 0.1  # StepLR factor
    grad_clip: float = 0.0  # clip the gradient norm to this value (see grad_clip_mode); 0 = off
    grad_clip_mode: str = "global"  # global (one norm over all parameters) | per_parameter (each tensor's own, as slim)
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    amp: str = "none"  # none | bf16 | fp16: the networks under autocast, the losses in float32; fp16 CUDA only
    compile: bool = False  # torch.compile the depth and pose networks (eager fallback with a warning); slower on CPU
    seed: int = 0  # seeds data order, augmentation and model randomness
    num_workers: int = 2  # DataLoader worker processes
    max_nonfinite_steps: int = 5  # stop after this many consecutive steps with a non-finite loss
    resume: str = ""  # checkpoint file or run folder to resume from, "auto" = latest in output.dir, "" = fresh


@dataclass
class ValConfig:
    every: int = 0  # validate every N optimizer steps; 0 = at the end of each epoch only
    max_batches: int = 0  # validation batches per run; 0 = the whole val split
    batch_size: int = 0  # 0 = train.batch_size


@dataclass
class EvalConfig:
    after_training: bool = False  # evaluate depth on the split's test_files.txt when training ends
    split: str = ""  # split for that evaluation; "" = data.split
    batch_size: int = 8  # evaluation batch size


@dataclass
class OutputConfig:
    dir: str = "runs/default"  # run folder: config.yaml, checkpoints/, TensorBoard events, metrics.json
    log_every: int = 50  # steps between log lines and TensorBoard scalars
    image_every: int = 500  # steps between TensorBoard images; 0 = never
    checkpoint_every: int = 0  # also checkpoint every N steps; 0 = only at the end of each epoch
    keep_checkpoints: int = 3  # keep the last K step/epoch checkpoints
    tensorboard: bool = True  # write TensorBoard events


def _default_losses() -> list[dict]:
    return [
        {"name": "monodepth2_photometric", "weight": 1.0},
        {"name": "edge_aware_smoothness", "weight": 1e-3},
    ]


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)  # dataset and augmentation
    model: ModelConfig = field(default_factory=ModelConfig)  # networks
    train: TrainConfig = field(default_factory=TrainConfig)  # optimisation
    val: ValConfig = field(default_factory=ValConfig)  # validation during training
    eval: EvalConfig = field(default_factory=EvalConfig)  # evaluation after training
    output: OutputConfig = field(default_factory=OutputConfig)  # run folder and logging
    losses: list[dict] = field(default_factory=_default_losses)  # loss entries {name, weight, ...}, summed
    imports: list[str] = field(default_factory=list)  # modules imported first: they register losses, networks, datasets


SPECIAL_KEYS = ("base", "add_losses", "remove_losses")


# ----------------------------------------------------------------------------------------------- YAML files
def _read_yaml(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        with open(path) as handle:
            data = yaml.safe_load(handle)
    except yaml.YAMLError as error:
        raise ConfigError(f"cannot parse YAML {path}: {error}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return data


def _deep_merge(base: dict, update: dict) -> dict:
    merged = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def load_yaml_chain(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict:
    """Load a YAML config resolving ``base:``, ``add_losses:`` and ``remove_losses:`` (see module docstring)."""
    path = Path(path).resolve()
    if path in _seen:
        chain = " -> ".join(str(p) for p in (*_seen, path))
        raise ConfigError(f"circular 'base:' chain: {chain}")
    data = _read_yaml(path)
    base_name = data.pop("base", None)
    add = data.pop("add_losses", None)
    remove = data.pop("remove_losses", None)
    merged: dict = {}
    if base_name is not None:
        if not isinstance(base_name, str):
            raise ConfigError(f"{path}: 'base' must be a file path string")
        merged = load_yaml_chain(path.parent / base_name, (*_seen, path))
    merged = _deep_merge(merged, data)
    if remove is not None:
        if not isinstance(remove, list) or not all(isinstance(n, str) for n in remove):
            raise ConfigError(f"{path}: 'remove_losses' must be a list of loss names")
        losses = merged.get("losses", _default_losses())
        present = {entry.get("name") for entry in losses}
        for name in remove:
            if name not in present:
                raise ConfigError(f"{path}: remove_losses: no inherited loss named '{name}' (have: {sorted(present)})")
        merged["losses"] = [entry for entry in losses if entry.get("name") not in remove]
    if add is not None:
        if not isinstance(add, list) or not all(isinstance(e, dict) for e in add):
            raise ConfigError(f"{path}: 'add_losses' must be a list of loss entries {{name: ..., weight: ...}}")
        merged["losses"] = list(merged.get("losses", _default_losses())) + copy.deepcopy(add)
    return merged


# ------------------------------------------------------------------------------------------ CLI overrides
def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b.0.c=value"`` -> (["a", "b", "0", "c"], parsed value)."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' is not of the form dotted.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"override '{text}': empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as error:
        raise ConfigError(f"override '{text}': cannot parse value: {error}") from None
    return key.split("."), value


def apply_override(tree: dict, parts: list[str], value: Any) -> None:
    """Set ``tree[parts...] = value``; list items are addressed by integer index (``losses.0.weight``)."""
    node: Any = tree
    for depth, part in enumerate(parts[:-1]):
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            node = _list_item(node, part, where)
        else:
            if part not in node or node[part] is None:
                node[part] = {}
            node = node[part]
            if not isinstance(node, (dict, list)):
                raise ConfigError(f"override '{'.'.join(parts)}': '{where}' is a value, not a section")
    last = parts[-1]
    if isinstance(node, list):
        index = _index(node, last, ".".join(parts), allow_append=True)
        if index == len(node):
            node.append(value)
        else:
            node[index] = value
    else:
        node[last] = value


def _index(node: list, part: str, where: str, allow_append: bool = False) -> int:
    try:
        index = int(part)
    except ValueError:
        raise ConfigError(f"'{where}': list items are addressed by index (0..{len(node) - 1})") from None
    limit = len(node) + (1 if allow_append else 0)
    if not 0 <= index < limit:
        raise ConfigError(f"'{where}': index {index} out of range (the list has {len(node)} items)")
    return index


def _list_item(node: list, part: str, where: str) -> Any:
    return node[_index(node, part, where)]


# --------------------------------------------------------------------------------------------- validation
def _type_name(annotation: Any) -> str:
    origin = typing.get_origin(annotation)
    if origin in (Union, types.UnionType):
        return " | ".join(_type_name(a) for a in typing.get_args(annotation))
    if origin is not None:
        args = ", ".join(_type_name(a) for a in typing.get_args(annotation))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    if annotation is type(None):
        return "null"
    return getattr(annotation, "__name__", str(annotation))


def coerce(value: Any, annotation: Any, where: str) -> Any:
    """Check ``value`` against a type annotation, converting where lossless (int -> float, "1e-4" -> float)."""
    if annotation is Any or annotation is inspect.Parameter.empty:
        return value
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for option in args:
            if option is type(None):
                continue
            try:
                return coerce(value, option, where)
            except ConfigError:
                continue  # the next option may fit; none fitting is reported below
        raise ConfigError(f"'{where}': expected {_type_name(annotation)}, got {value!r}")
    if origin in (list, tuple, typing.Sequence, __import__("collections.abc").abc.Sequence):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"'{where}': expected {_type_name(annotation)} (a list), got {value!r}")
        item_type = args[0] if args else Any
        return [coerce(v, item_type, f"{where}.{i}") for i, v in enumerate(value)]
    if origin is dict or annotation is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"'{where}': expected a mapping, got {value!r}")
        return value
    if annotation is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"'{where}': expected bool (true/false), got {value!r}")
    if annotation is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"'{where}': expected int, got {value!r}")
    if annotation is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)  # YAML 1.1 reads 1e-4 (no dot) as a string
            except ValueError:
                pass
        raise ConfigError(f"'{where}': expected float, got {value!r}")
    if annotation is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"'{where}': expected str, got {value!r}")
    return value


def _from_dict(cls: type, data: dict, where: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"'{where or 'config'}': expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in names:
            path = f"{where}.{key}" if where else str(key)
            raise ConfigError(unknown_message("key", path, names))
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        path = f"{where}.{f.name}" if where else f.name
        annotation = hints[f.name]
        if dataclasses.is_dataclass(annotation):
            kwargs[f.name] = _from_dict(annotation, data[f.name] or {}, path)
        elif annotation is dict and isinstance(data[f.name], dict) and f.default_factory is not dataclasses.MISSING:
            # A registry entry ({name: ..., params}) naming the default class merges into the default entry
            # (model.depth.num_layers=50 keeps name: resnet_depth); another name starts from that class's defaults.
            default = f.default_factory()
            same = data[f.name].get("name", default.get("name")) == default.get("name")
            kwargs[f.name] = _deep_merge(default, data[f.name]) if same else data[f.name]
        else:
            kwargs[f.name] = coerce(data[f.name], annotation, path)
    return cls(**kwargs)


def _check_entry(registry: Registry, entry: Any, where: str, injected: tuple[str, ...]) -> dict:
    """Validate a registry entry ``{name, **params}`` against the registered class's signature."""
    if not isinstance(entry, dict):
        raise ConfigError(f"'{where}': expected a mapping {{name: ..., ...}}, got {entry!r}")
    if "name" not in entry:
        raise ConfigError(f"'{where}': missing 'name' (registered {registry.plural}: {', '.join(registry.names())})")
    name = entry["name"]
    cls = registry.get(name, where=f"{where}.name")
    params = {k: v for k, v in entry.items() if k != "name"}
    registry.validate(name, params, where, injected=injected)
    try:
        hints = typing.get_type_hints(cls.__init__)
    except Exception:  # an annotation that cannot be resolved: skip type checks, keys were checked
        hints = {}
    checked = {"name": name}
    for key, value in params.items():
        checked[key] = coerce(value, hints.get(key, Any), f"{where}.{key}")
    return checked


INJECTED_NETWORK_KEYS = ("scales", "frame_ids")
INJECTED_LOSS_KEYS = ("frame_ids",)


def validate_registries(cfg: Config) -> None:
    """Check network, loss and dataset names and parameters against the registries (a lookup imports the
    registered package: ``plgin_train.registry``)."""
    import_modules(cfg.imports)
    DATASETS.get(cfg.data.dataset, where="data.dataset")
    cfg.model.depth = _check_entry(NETWORKS, cfg.model.depth, "model.depth", INJECTED_NETWORK_KEYS)
    cfg.model.pose = _check_entry(NETWORKS, cfg.model.pose, "model.pose", INJECTED_NETWORK_KEYS)
    # A loss may have its own 'scales' parameter (e.g. which depth scale WCL uses): only frame_ids and the
    # model's scales are injected, and 'scales' stays settable when the loss declares it.
    cfg.losses = [_check_entry(LOSSES, entry, f"losses.{i}", INJECTED_LOSS_KEYS) for i, entry in enumerate(cfg.losses)]
    _check_choice(cfg.train.device.split(":")[0], ("auto", "cpu", "cuda"), "train.device")
    _check_choice(cfg.train.amp, ("none", "bf16", "fp16"), "train.amp")
    _check_choice(cfg.model.reverse_pose, ("invert", "network"), "model.reverse_pose")
    _check_choice(cfg.data.intrinsics_convention, ("monodepth2", "pixel_centre"), "data.intrinsics_convention")
    _check_choice(cfg.data.scale_crop_draw, ("batch", "sample"), "data.scale_crop_draw")
    _check_choice(cfg.train.grad_clip_mode, ("global", "per_parameter"), "train.grad_clip_mode")
    _check_choice(cfg.data.gt_depth_source, ("camera_z", "lidar_x"), "data.gt_depth_source")
    _check_choice(cfg.data.gt_rounding, ("round", "monodepth2"), "data.gt_rounding")
    _check_choice(cfg.data.synthetic.kind, ("", "raw", "odom"), "data.synthetic.kind")
    if not cfg.data.frame_ids or cfg.data.frame_ids[0] != 0 or len(set(cfg.data.frame_ids)) != len(cfg.data.frame_ids):
        raise ConfigError(f"'data.frame_ids': must start with 0 (the target) and be unique, got {cfg.data.frame_ids}")
    if not cfg.losses:
        raise ConfigError("'losses': at least one loss entry is needed")


#: Settings that must be at least 1 (sizes, counts, rates that divide or repeat something).
AT_LEAST_ONE = (
    "data.height",
    "data.width",
    "data.synthetic.height",
    "data.synthetic.width",
    "data.synthetic.drives",
    "data.synthetic.frames",
    "train.batch_size",
    "train.epochs",
    "train.max_nonfinite_steps",
    "eval.batch_size",
    "output.log_every",
    "output.keep_checkpoints",
    "data.synthetic.dates",
    "data.synthetic.test_drives",
)
#: Settings that must be >= 0 (0 means "off", "no limit" or "the default", see each key's comment).
NON_NEGATIVE = (
    "data.scale_crop",
    "train.max_steps",
    "train.weight_decay",
    "train.scheduler_step",
    "train.grad_clip",
    "train.num_workers",
    "val.every",
    "val.max_batches",
    "val.batch_size",
    "output.image_every",
    "output.checkpoint_every",
    "data.synthetic.moving_cars",
    "data.synthetic.exposure",
)
#: Settings that must be > 0.
POSITIVE = ("train.lr", "train.scheduler_gamma")


def validate_values(cfg: Config) -> None:
    """Check the numeric ranges of sizes, counts, rates and steps (the tables above) and of the Adam betas.

    Raises:
        ConfigError: naming the dotted key, the allowed range and the value (NaN and inf are out of range).
    """

    def value_of(where: str) -> Any:
        node: Any = cfg
        for part in where.split("."):
            node = getattr(node, part)
        return node

    for where in AT_LEAST_ONE:
        if not value_of(where) >= 1:
            raise ConfigError(f"'{where}': must be at least 1, got {value_of(where)!r}")
    for where in NON_NEGATIVE:
        value = value_of(where)
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(
                f"'{where}': must be a finite number >= 0 (0 = off or the default, see the key's comment), "
                f"got {value!r}"
            )
    for where in POSITIVE:
        value = value_of(where)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"'{where}': must be a finite number > 0, got {value!r}")
    betas = cfg.train.betas
    if len(betas) != 2 or not all(0 <= beta < 1 for beta in betas):
        raise ConfigError(f"'train.betas': must be two numbers in [0, 1), got {betas!r}")
    scales = cfg.model.scales
    if not scales or min(scales) < 0 or len(set(scales)) != len(scales):
        raise ConfigError(f"'model.scales': must be distinct integers >= 0, got {scales!r}")
    syn = cfg.data.synthetic
    if syn.dates > 5:
        raise ConfigError(f"'data.synthetic.dates': must be at most 5 (KITTI's recording dates), got {syn.dates!r}")
    if syn.kind and syn.dates > syn.drives:
        raise ConfigError(
            f"'data.synthetic.dates': must be at most data.synthetic.drives ({syn.drives}), got {syn.dates!r}"
        )
    if syn.kind and syn.test_drives >= syn.drives:
        raise ConfigError(
            f"'data.synthetic.test_drives': must be less than data.synthetic.drives ({syn.drives}), "
            f"got {syn.test_drives!r}"
        )
    if syn.exposure > 0.5:
        raise ConfigError(f"'data.synthetic.exposure': must be in [0, 0.5], got {syn.exposure!r}")


def _check_choice(value: str, choices: tuple[str, ...], where: str) -> None:
    if value not in choices:
        raise ConfigError(f"'{where}': expected one of {', '.join(repr(c) for c in choices)}, got {value!r}")


# ---------------------------------------------------------------------------------------------- public API
def config_file(name: str | Path) -> Path:
    """The file of ``--config NAME``: a path, or a bare name of the project's configs (``monodepth2_wcl``).

    Raises:
        ConfigError: neither exists; the message lists the config names.
    """
    found = find_config(name)
    if found is None:
        raise ConfigError(
            f"config file not found: {name} (not a file, nor a config name under {CONFIGS_DIR}: "
            f"{', '.join(available_configs())})"
        )
    return found


def load_config(
    path: str | Path | None = None, overrides: list[str] | None = None, check_registries: bool = True
) -> Config:
    """Load defaults <- YAML chain <- overrides and validate (see the module docstring).

    ``path`` is a YAML file or a bare config name (``config_file``).

    Raises:
        ConfigError: naming the dotted key for unknown keys, wrong types, values out of range and unknown
            registry names.
    """
    tree = load_yaml_chain(config_file(path)) if path is not None else {}
    for text in overrides or []:
        parts, value = parse_override(text)
        if parts[0] == "losses" and "losses" not in tree:
            tree["losses"] = _default_losses()
        apply_override(tree, parts, value)
    for key in SPECIAL_KEYS:
        if key in tree:
            raise ConfigError(f"'{key}' is only valid at the top of a YAML file")
    cfg = _from_dict(Config, tree, "")
    validate_values(cfg)
    if check_registries:
        validate_registries(cfg)
    return cfg


def config_to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


def config_from_dict(data: dict, check_registries: bool = True) -> Config:
    """Rebuild a Config from ``config_to_dict`` output (e.g. the copy saved in a checkpoint)."""
    cfg = _from_dict(Config, copy.deepcopy(data), "")
    validate_values(cfg)
    if check_registries:
        validate_registries(cfg)
    return cfg


def dump_config(cfg: Config) -> str:
    return yaml.safe_dump(config_to_dict(cfg), sort_keys=False, default_flow_style=None)


def save_config(cfg: Config, path: str | Path) -> None:
    """Write the resolved config as YAML (loading it back with ``load_config`` repeats the run exactly)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(dump_config(cfg))
