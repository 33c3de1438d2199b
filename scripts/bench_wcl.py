"""Sinkhorn engines for WCL: forward + backward time, peak memory and accuracy on realistic clouds.

    python scripts/bench_wcl.py [--sizes 832 3328 13312 53248] [--batches 4 12] [--device cpu] [--threads 1]
        [--backends unrolled envelope online online-anneal keops pot geomloss] [--iters 100]
        [--time_limit 120] [--memory_limit_gb 16] [--reference_iters 2000] [--reference_limit 240]
        [--cache data/bench_wcl_cache]
    python scripts/bench_wcl.py --loss_call [--batches 12] [--backends unrolled envelope online keops]

Clouds: the synthetic street of ``plgin_train.data.synthetic`` (road, building
facades, parked cars, poles; sky and anything farther capped at 80 m) rendered as a 128 x 416 depth image from
frame 5 + 3 b of drive 0 for batch item b, back-projected on a regular grid with random offsets: every 16th
row and 4th column (832 points, the paper's grid), (8, 2) for 3,328, (4, 1) for 13,312, every pixel for 53,248.
The second cloud is the first with 3 % Gaussian depth noise along the rays, turned by 0.5 degrees about a
random axis and moved by 30 cm in a random direction. Both are float32 for the engines.

Rows, all at eps = 1e-3 and ``--iters`` iterations unless stated, value = ``<P, C>``, gradients of its sum:

* ``unrolled``, ``envelope``, ``online``, ``keops``: the backends of ``plgin_train.ot``
  (``online`` with its default kernel truncation, ``plgin_train.ot.truncation``);
  ``online-full``: the online backend without truncation (every block of the cost: what truncation saves);
  ``online-eager``: ``online-full`` without ``torch.compile`` (eager blocks: what the fusion saves);
  ``online-anneal``: the online backend with eps-scaling (the ``wcl_converged`` config's engine);
  ``online (memory only)``: where a full online cell would exceed the time limit, one iteration, to show
  that its memory does not depend on the size (nor, see the tests, on the iterations); its time is not a result.
* ``pot``: POT's ``sinkhorn2(method="sinkhorn_log", stopThr=0)`` on each item (POT does not batch), gradient by
  autograd through its iterations, with our difference-form cost matrix (``ot.dist`` is the expanded form).
* ``geomloss``: ``SamplesLoss("sinkhorn", p=2, blur=sqrt(eps / 2), debias=False)`` with ``scaling`` chosen for
  ~``--iters`` annealed iterations (GeomLoss always anneals; batches use its dense "tensorized" path); its value
  is recomputed as ``<P, C>`` of the plan of its row potential with exact column marginals (``softmax_moments``;
  GeomLoss returns the regularised dual value of ``C / 2``).
* ``floor``: 200 half-iterations' worth of ``torch.logsumexp`` over a (B, n, n) float32 tensor (timed on 3 calls
  and scaled): "benign" values (standard normal) and "-C/eps" values (the pair's real argument, on which CPU
  ``exp`` underflows and is ~10x slower).

Columns: time of one forward + backward; peak memory as the increase of the process' peak resident set (VmHWM,
reset to the current resident set through ``/proc/self/clear_refs``) over its resident set after loading the
inputs and a warm-up run on a tiny cloud (compilation), each cell in a fresh subprocess (on CUDA:
``torch.cuda.max_memory_allocated`` over ``memory_allocated``);
value error relative to a float64 converged reference (eps-scaling, then alternating iterations until the
marginal L1 error is below 1e-4 or ``--reference_iters``; computed on as many leading items as fit
``--reference_limit`` seconds); cosine between the gradient (x and y, those items) and the reference's envelope
gradient (references are cached in ``--cache``, keyed by size, batch, seed and iterations). ``vs EMD`` is the mean
(and the minimum) over the items of ``<P, C>`` over POT's exact OT cost (``ot.emd2``, sizes <= 3,328); the note
counts the items within 1 % of it.

``--loss_call`` times instead one call of the WCL loss module itself (``plgin_train.losses.wcl``) as the trainer
makes it, per backend: batch ``B`` (the largest of ``--batches``) at 416 x 128, frames (0, -1, 1), the paper's
grid (16, 4) (832 points per cloud), eps 1e-3, ``--iters`` iterations; the two pairs and two directions are one
Sinkhorn batch of 4 B. Inputs are the synthetic street's true depth maps and relative poses (leaves that require
gradients). Columns: forward s, backward s, peak MB (measured as above, in a fresh process per backend).

A cell whose estimate (from the last measured cell of the same method, else a model) exceeds ``--time_limit``
seconds or the memory limit (``--memory_limit_gb``, at most 70 % of the memory available at start) is skipped and
says so; a cell still running after 1.5 x the time limit is killed.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import queue
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from plgin_train.data import synthetic  # noqa: E402
from plgin_train.errors import add_debug_flag, one_line_errors  # noqa: E402
from plgin_train.ot import keops_available, sinkhorn_cost, sinkhorn_potentials, squared_distances  # noqa: E402
from plgin_train.ot.online import softmax_moments  # noqa: E402

EPS = 1e-3
#: Points per cloud -> (n_c, n_r) grid on the 128 x 416 image.
GRIDS = {832: (16, 4), 3328: (8, 2), 13312: (4, 1), 53248: (1, 1)}
METHODS = ("unrolled", "envelope", "online", "online-full", "online-eager", "online-anneal", "keops", "pot", "geomloss")
#: Methods whose work grows slower than the (B, n, n) cost: kernel truncation reduces ~ B n^1.5 terms here.
TRUNCATED = ("online", "online-anneal", "online-memory")
#: Estimates used until a method has a measured cell: seconds per element of the (B, n, n) cost and per
#: iteration (forward and backward), and bytes per element at the peak; rough rates of a 2-core CPU, used only
#: to decide whether a cell fits the time and memory limits.
TIME_MODEL = {
    "unrolled": 1e-8,
    "envelope": 4e-9,
    "online": 5e-10,
    "online-full": 1.5e-9,
    "online-eager": 4e-9,
    "online-anneal": 1e-9,
    "keops": 4e-8,
    "pot": 3e-8,
    "geomloss": 8e-9,
    "online-memory": 5e-10,
}
MEMORY_MODEL = {
    "unrolled": 20,
    "envelope": 20,
    "online": 0,
    "online-full": 0,
    "online-eager": 0,
    "online-anneal": 0,
    "keops": 0,
    "pot": 0,
    "geomloss": 24,
    "online-memory": 0,
}


def work(method: str, batch: int, n: int) -> float:
    """The time model's unit of work of a cell: ``B n^2`` cost entries, or for the truncated engines
    ``B n^1.5 sqrt(832)`` (the same at the paper's 832 points, growing as measured between 832 and 3,328)."""
    return batch * n * (math.sqrt(n * 832) if method in TRUNCATED else n)


# ------------------------------------------------------------------------------------------------ clouds


def street_clouds(batch: int, points: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """float64 (batch, points, 3) clouds as described in the module docstring."""
    n_c, n_r = GRIDS[points]
    calib = synthetic.make_calibration(128, 416)
    poses = synthetic.drive_trajectory(seed, 0, 5 + 3 * batch)
    scene = synthetic.build_scene(seed, 0, poses[:, 0, 3].min() - 40.0, poses[:, 0, 3].max() + 150.0)
    rng = np.random.default_rng(seed)
    inv_K = np.linalg.inv(calib.K)
    xs, ys = [], []
    for b in range(batch):
        world_T_cam = poses[5 + 3 * b] @ np.linalg.inv(calib.rect_T_velo(2))
        _, depth = synthetic.render_view(scene, world_T_cam, calib.K, 128, 416, supersample=1)
        depth = np.where(depth > 0, np.minimum(depth, 80.0), 80.0)
        m_c, m_r = rng.integers(n_c), rng.integers(n_r)
        v, u = np.meshgrid(np.arange(m_c, 128, n_c), np.arange(m_r, 416, n_r), indexing="ij")
        d = depth[v, u].reshape(-1, 1)
        rays = (inv_K @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])).T
        noisy = rays * d * (1.0 + 0.03 * rng.standard_normal(d.shape))
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        rotation = synthetic.rotation_from_rotvec(tuple(axis * math.radians(0.5)))
        shift = rng.standard_normal(3)
        xs.append(rays * d)
        ys.append(noisy @ rotation.T + 0.3 * shift / np.linalg.norm(shift))
    return torch.from_numpy(np.ascontiguousarray(np.stack(xs))), torch.from_numpy(np.ascontiguousarray(np.stack(ys)))


# --------------------------------------------------------------------------------------------- methods


def run_sinkhorn(x: torch.Tensor, y: torch.Tensor, method: str, iters: int) -> tuple[torch.Tensor, int]:
    options = {
        "online-anneal": {"backend": "online", "anneal": True},
        "online-full": {"backend": "online", "truncate": False},
        "online-eager": {"backend": "online", "fuse": False, "truncate": False},
        "online-memory": {"backend": "online"},
    }.get(method, {"backend": method})
    n_iters = 1 if method == "online-memory" else iters
    value = sinkhorn_cost(x, y, EPS, n_iters, **options)
    value.sum().backward()
    return value.detach(), n_iters


def run_pot(x: torch.Tensor, y: torch.Tensor, iters: int) -> tuple[torch.Tensor, int]:
    import ot

    values = []
    for b in range(x.shape[0]):
        weights = torch.full((x.shape[1],), 1.0 / x.shape[1], dtype=x.dtype, device=x.device)
        cost = squared_distances(x[b : b + 1], y[b : b + 1])[0]
        value = ot.sinkhorn2(weights, weights, cost, EPS, method="sinkhorn_log", numItermax=iters, stopThr=0.0)
        value.backward()  # item by item, so that only one item's unrolled graph is alive
        values.append(value.detach())
    return torch.stack(values), iters


def geomloss_scaling(x: torch.Tensor, y: torch.Tensor, iters: int) -> tuple[float, float, int]:
    """GeomLoss' blur, the scaling that gives ~``iters`` annealed iterations, and that iteration count."""
    points = torch.cat([x.detach(), y.detach()], dim=1)
    diameter = float((points.amax(1) - points.amin(1)).square().sum(1).max().sqrt())
    blur = math.sqrt(EPS / 2)
    steps = max(iters - 2, 1)
    scaling = math.exp(-math.log(diameter / blur) / steps)
    return blur, scaling, steps + 2


def run_geomloss(x: torch.Tensor, y: torch.Tensor, iters: int) -> tuple[torch.Tensor, int]:
    from geomloss import SamplesLoss

    blur, scaling, count = geomloss_scaling(x, y, iters)
    loss = SamplesLoss("sinkhorn", p=2, blur=blur, scaling=scaling, debias=False, backend="tensorized")
    loss(x, y).sum().backward()
    with torch.no_grad():
        potentials = SamplesLoss(
            "sinkhorn", p=2, blur=blur, scaling=scaling, debias=False, backend="tensorized", potentials=True
        )
        f_half, _ = potentials(x, y)
        # GeomLoss: P = a b exp((F + G - C / 2) / (eps / 2)) -> log u = log a + 2 F / eps; the plan is formed
        # from u with exact column marginals, as the engine forms its own (plgin_train.ot.core).
        log_w = -math.log(x.shape[1])
        f = log_w + 2.0 * f_half / EPS
        log_b = torch.full(y.shape[:2], -math.log(y.shape[1]), dtype=y.dtype, device=y.device)
        value, _, _ = softmax_moments(x.transpose(1, 2), y.transpose(1, 2), f, log_b, 1.0, 1.0 / EPS, 256, need_y=False)
    return value, count


def status_kib(field: str) -> int:
    """A ``/proc/self/status`` field in KiB (``VmRSS``: resident now, ``VmHWM``: peak resident)."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"bench_wcl: no {field} in /proc/self/status")


def reset_peak_memory(device: torch.device) -> float:
    """Start a peak measurement; returns the baseline in MiB.

    CPU: writing 5 to ``/proc/self/clear_refs`` resets the peak resident set (VmHWM) to the current one, so that
    the import and compilation peaks before the cell do not hide it; without that file, the peak of
    ``getrusage`` is used, which can only under-report."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
        torch.cuda.reset_peak_memory_stats(device)
        return torch.cuda.memory_allocated(device) / 2**20
    try:
        with open("/proc/self/clear_refs", "w") as clear_refs:
            clear_refs.write("5")
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return status_kib("VmRSS") / 1024


def peak_memory_mb(device: torch.device) -> float:
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20
    try:
        return status_kib("VmHWM") / 1024
    except (OSError, RuntimeError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def cell_worker(method: str, inputs: str, output: str, iters: int, device: str, threads: int, results) -> None:
    """One cell in a fresh process: warm up on a tiny cloud, then time one forward + backward."""
    torch.set_num_threads(threads)
    device = torch.device(device)
    data = torch.load(inputs, weights_only=True)
    x = data["x"].float().to(device).requires_grad_(True)
    y = data["y"].float().to(device).requires_grad_(True)

    def run(a: torch.Tensor, b: torch.Tensor, count: int) -> tuple[torch.Tensor, int]:
        if method == "pot":
            return run_pot(a, b, count)
        if method == "geomloss":
            return run_geomloss(a, b, count)
        return run_sinkhorn(a, b, method, count)

    # The warm-up cloud is large enough for every code path of the timed one (the online backend truncates
    # from 128 points on, and compiles its kernels for batches of 2 and 1 at first use), so no compilation is timed.
    tiny = tuple(t[:2, :512].detach().contiguous().requires_grad_(True) for t in (x, y))
    run(*tiny, min(iters, 5))
    baseline = reset_peak_memory(device)
    start = time.perf_counter()
    value, count = run(x, y, iters)
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    seconds = time.perf_counter() - start
    peak = peak_memory_mb(device) - baseline
    torch.save(
        {"value": value.double().cpu(), "grad_x": x.grad.double().cpu(), "grad_y": y.grad.double().cpu()}, output
    )
    results.put({"seconds": seconds, "peak_mb": peak, "iters": count})


def street_depths(batch: int, seed: int = 0) -> dict:
    """True 128 x 416 depth of frames t - 1, t, t + 1 (t = 5 + 3 b) of drive 0 and the relative poses, float32."""
    calib = synthetic.make_calibration(128, 416)
    poses = synthetic.drive_trajectory(seed, 0, 7 + 3 * batch)
    scene = synthetic.build_scene(seed, 0, poses[:, 0, 3].min() - 40.0, poses[:, 0, 3].max() + 150.0)
    cam_T_velo = calib.rect_T_velo(2)
    depths: dict[int, list] = {-1: [], 0: [], 1: []}
    transforms: dict[tuple[int, int], list] = {}
    for b in range(batch):
        world_T_cam = {f: poses[5 + 3 * b + f] @ np.linalg.inv(cam_T_velo) for f in (-1, 0, 1)}
        for f in (-1, 0, 1):
            _, depth = synthetic.render_view(scene, world_T_cam[f], calib.K, 128, 416, supersample=1)
            depths[f].append(np.where(depth > 0, np.minimum(depth, 80.0), 80.0))
        for f in (-1, 1):
            # ("T", a, b) maps camera a's points into camera b (plgin_train.schema).
            transforms.setdefault((0, f), []).append(np.linalg.inv(world_T_cam[f]) @ world_T_cam[0])
            transforms.setdefault((f, 0), []).append(np.linalg.inv(world_T_cam[0]) @ world_T_cam[f])
    inv_K = np.linalg.inv(calib.K)
    return {
        "depth": {f: torch.from_numpy(np.stack(d)[:, None]).float() for f, d in depths.items()},
        "T": {k: torch.from_numpy(np.stack(v)).float() for k, v in transforms.items()},
        "inv_K": torch.from_numpy(np.broadcast_to(inv_K, (batch, 3, 3)).copy()).float(),
    }


def loss_call_worker(backend: str, inputs: str, iters: int, device: str, threads: int, results) -> None:
    """One WCL loss call (forward, then backward) in a fresh process, after a warm-up call."""
    from plgin_train.losses.wcl import WassersteinConsistencyLoss

    torch.set_num_threads(threads)
    device = torch.device(device)
    data = torch.load(inputs, weights_only=True)
    loss = WassersteinConsistencyLoss(weight=0.5, eps=EPS, n_iters=iters, n_c=16, n_r=4, backend=backend)

    def leaves() -> tuple[dict, dict, list]:
        # Fresh leaves per call (on the CPU ``to`` returns the same tensor, whose ``grad`` would accumulate the
        # warm-up call's gradient into the measured one).
        outputs = {("depth", f, 0): d.to(device).clone().requires_grad_(True) for f, d in data["depth"].items()}
        outputs |= {("T",) + k: t.to(device).clone().requires_grad_(True) for k, t in data["T"].items()}
        return {("inv_K", 0): data["inv_K"].to(device)}, outputs, list(outputs.values())

    batch, outputs, params = leaves()
    loss(batch, outputs)["wcl"].backward()  # warm-up (compilation)
    batch, outputs, params = leaves()
    torch.manual_seed(0)  # the same grid offsets for every backend
    baseline = reset_peak_memory(device)
    start = time.perf_counter()
    value = loss(batch, outputs)["wcl"]
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    middle = time.perf_counter()
    value.backward()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    end = time.perf_counter()
    peak = peak_memory_mb(device) - baseline
    grad_norm = float(sum(p.grad.double().square().sum() for p in params).sqrt())
    results.put(
        {
            "forward": middle - start,
            "backward": end - middle,
            "peak_mb": peak,
            "value": float(value.detach()),
            "grad_norm": grad_norm,
        }
    )


def loss_call_table(args: argparse.Namespace) -> None:
    batch = max(args.batches)
    backends = [b for b in args.backends if b in ("unrolled", "envelope", "online", "keops")]
    print(
        f"One WCL loss call: batch {batch}, 416 x 128, frames (0, -1, 1), grid (16, 4) = 832 points per cloud, "
        f"eps {EPS}, {args.iters} iterations (one Sinkhorn batch of {4 * batch})\n"
    )
    print("| backend | gradient | forward s | backward s | total s | peak MB | loss | gradient norm |")
    print("|---|---|---|---|---|---|---|---|")
    context = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory() as folder:
        inputs = os.path.join(folder, "depths.pt")
        torch.save(street_depths(batch), inputs)
        for backend in backends:
            reason = method_available(backend)
            if reason is not None:
                print(f"| {backend} | - | - | - | - | - | - | skipped: {reason} |")
                continue
            results = context.Queue()
            process = context.Process(
                target=loss_call_worker, args=(backend, inputs, args.iters, args.device, args.threads, results)
            )
            process.start()
            try:
                outcome = results.get(timeout=1.5 * args.time_limit)
            except queue.Empty:
                process.kill()
                print(f"| {backend} | - | - | - | - | - | - | killed after {1.5 * args.time_limit:.0f} s |")
                continue
            finally:
                process.join()
            grad = "unrolled" if backend == "unrolled" else "envelope"
            print(
                f"| {backend} | {grad} | {outcome['forward']:.2f} | {outcome['backward']:.2f} | "
                f"{outcome['forward'] + outcome['backward']:.2f} | {outcome['peak_mb']:.0f} | "
                f"{outcome['value']:.4f} | {outcome['grad_norm']:.4g} |",
                flush=True,
            )
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")


# ------------------------------------------------------------------------------------------- harness


def available_memory_bytes() -> int:
    with open("/proc/meminfo") as meminfo:
        for line in meminfo:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("bench_wcl: no MemAvailable in /proc/meminfo")


def floor_seconds(x: torch.Tensor, y: torch.Tensor, realistic: bool, device: torch.device) -> float:
    """200 half-iterations' worth of torch.logsumexp over (B, n, n), from 3 timed calls (after one untimed)."""
    if realistic:
        argument = squared_distances(x.float().to(device), y.float().to(device)) * (-1.0 / EPS)
    else:
        argument = torch.randn(x.shape[0], x.shape[1], y.shape[1], device=device)
    torch.logsumexp(argument, dim=2)
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    start = time.perf_counter()
    for dim in (2, 1, 2):
        torch.logsumexp(argument, dim=dim)
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return (time.perf_counter() - start) / 3 * 200


def reference(x: torch.Tensor, y: torch.Tensor, iters: int, limit: float, device: torch.device):
    """float64 converged reference on the leading items that fit ``limit`` seconds: value, gradients, error."""
    items = x.shape[0]
    # seconds per element and half-iteration, float64 fused: the 2-core CPU's rate, and a conservative one for a GPU
    rate = 3e-9 if device.type == "cpu" else 2e-11
    while items > 1 and rate * items * x.shape[1] * y.shape[1] * 2 * (100 + iters) > limit:
        items -= 1
    if rate * items * x.shape[1] * y.shape[1] * 2 * (100 + iters) > limit:
        return None
    xr, yr = x[:items].to(device), y[:items].to(device)
    result = sinkhorn_potentials(xr, yr, EPS, 100 + iters, backend="online", anneal=True, anneal_iters=100, tol=1e-4)
    xt, yt = xr.transpose(1, 2), yr.transpose(1, 2)
    # The envelope gradient of <P, C>: 2 sum_j P_ij (x_i - y_j) and 2 sum_i P_ij (y_j - x_i).
    log_b = torch.full(yr.shape[:2], -math.log(yr.shape[1]), dtype=yr.dtype, device=yr.device)
    value, moment_x, moment_y = softmax_moments(xt, yt, result.f, log_b, 1.0, 1.0 / EPS, 256)
    return {
        "items": items,
        "value": value.cpu(),
        "grad_x": 2.0 * moment_x.transpose(1, 2).cpu(),
        "grad_y": 2.0 * moment_y.transpose(1, 2).cpu(),
        "error": float(result.error.max()),
        "iterations": result.iterations,
    }


def exact_ot(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor | None:
    """POT's exact OT cost per item, or None without POT (the "vs EMD" column is then left empty)."""
    try:
        import ot
    except ImportError:
        return None

    weights = np.full(x.shape[1], 1.0 / x.shape[1])
    return torch.tensor(
        [
            ot.emd2(weights, weights, squared_distances(x[b : b + 1], y[b : b + 1])[0].numpy(), numItermax=10**8)
            for b in range(x.shape[0])
        ]
    )


def method_available(method: str) -> str | None:
    """None, or why the method cannot run here."""
    if method == "keops" and not keops_available():
        return "pykeops not installed (pip install pykeops)"
    if method == "geomloss":
        try:
            import geomloss  # noqa: F401
        except ImportError:
            return "geomloss not installed (pip install geomloss)"
    return None


def run_cell(method: str, inputs: str, iters: int, args: argparse.Namespace, limit: float) -> dict:
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    output = inputs + f".{method}.out"
    process = context.Process(
        target=cell_worker, args=(method, inputs, output, iters, args.device, args.threads, results)
    )
    process.start()
    deadline = time.perf_counter() + limit
    outcome = None
    while outcome is None:
        try:
            outcome = results.get(timeout=1.0)
        except queue.Empty:
            if not process.is_alive():
                return {"note": f"failed (exit code {process.exitcode})"}
            if time.perf_counter() > deadline:
                process.kill()
                process.join()
                return {"note": f"killed after {limit:.0f} s"}
    process.join()
    outcome.update(torch.load(output, weights_only=True))
    os.remove(output)
    return outcome


def accuracy(outcome: dict, ref: dict | None) -> tuple[str, str]:
    if ref is None or "value" not in outcome:
        return "no ref.", "no ref."
    items = min(ref["items"], outcome["value"].shape[0])
    error = ((outcome["value"][:items] - ref["value"][:items]) / ref["value"][:items]).abs().max().item()
    mine = torch.cat([outcome["grad_x"][:items].flatten(), outcome["grad_y"][:items].flatten()])
    theirs = torch.cat([ref["grad_x"][:items].flatten(), ref["grad_y"][:items].flatten()])
    cosine = torch.nn.functional.cosine_similarity(mine, theirs, dim=0).item()
    return f"{100 * error:.2f} %", f"{cosine:.3f}"


def device_argument(text: str) -> str:
    """``--device``: a torch device name that exists on this machine."""
    try:
        device = torch.device(text)
    except RuntimeError:
        raise argparse.ArgumentTypeError(f"not a device name: {text!r} (cpu, cuda or cuda:N)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise argparse.ArgumentTypeError(f"{text!r}: no CUDA device is available")
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=sorted(GRIDS), choices=sorted(GRIDS))
    parser.add_argument("--batches", type=int, nargs="+", default=[4, 12])
    parser.add_argument("--backends", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--device", type=device_argument, default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="intra-op threads (1: reproducible on a shared CPU)")
    parser.add_argument("--iters", type=int, default=100)
    parser.add_argument("--time_limit", type=float, default=120.0)
    parser.add_argument("--memory_limit_gb", type=float, default=16.0)
    parser.add_argument("--reference_iters", type=int, default=2000)
    parser.add_argument("--reference_limit", type=float, default=240.0)
    parser.add_argument("--cache", default=str(REPO / "data" / "bench_wcl_cache"), help="reference cache folder")
    parser.add_argument("--loss_call", action="store_true", help="time one WCL loss call per backend instead")
    add_debug_flag(parser)
    args = parser.parse_args()
    with one_line_errors(args.debug):
        run(args)


def run(args: argparse.Namespace) -> None:
    """Print the engine table (or the loss-call table with ``--loss_call``)."""
    torch.set_num_threads(args.threads)
    if args.loss_call:
        print(
            f"torch {torch.__version__}, device {args.device}, {args.threads} thread(s), "
            f"load average {os.getloadavg()[0]:.2f}\n"
        )
        loss_call_table(args)
        return
    device = torch.device(args.device)
    # A cell's working set lives on the device: on a GPU the limit is its free memory, not the host's.
    free = torch.cuda.mem_get_info(device)[0] if device.type == "cuda" else available_memory_bytes()
    memory_limit = min(args.memory_limit_gb * 2**30, 0.7 * free)
    rates: dict[str, float] = {}
    print(
        f"torch {torch.__version__}, device {device}, {args.threads} thread(s), eps {EPS}, {args.iters} iterations, "
        f"load average {os.getloadavg()[0]:.2f}, memory limit {memory_limit / 2**30:.1f} GB\n"
    )
    print("| n | B | method | iters | fwd+bwd s | peak MB | value err | grad cos | vs EMD | note |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for n in args.sizes:
            x_all, y_all = street_clouds(max(args.batches), n)
            # The engines see float32 coordinates: the reference and EMD solve that same problem.
            x_all, y_all = x_all.float().double(), y_all.float().double()
            cached = Path(args.cache) / f"reference_{n}_{max(args.batches)}_{args.reference_iters}.pt"
            ref = torch.load(cached, weights_only=True) if cached.exists() else None
            if ref is None:
                ref = reference(x_all, y_all, args.reference_iters, args.reference_limit, device)
                if ref is not None:  # a reference that did not fit the time limit is not cached as missing
                    cached.parent.mkdir(parents=True, exist_ok=True)
                    torch.save(ref, cached)
            emd = exact_ot(x_all, y_all) if n <= 3328 else None
            if ref is not None:
                print(
                    f"| {n} | - | reference (float64) | {ref['iterations']} | - | - | - | - | - | first "
                    f"{ref['items']} items, marginal error {ref['error']:.1e} |",
                    flush=True,
                )
            else:
                print(
                    f"| {n} | - | reference (float64) | - | - | - | - | - | - | none: beyond --reference_limit "
                    f"{args.reference_limit:g} s (value err / grad cos read 'no ref.') |",
                    flush=True,
                )
            for batch in sorted(args.batches):
                x, y = x_all[:batch], y_all[:batch]
                inputs = os.path.join(folder, f"cloud_{n}_{batch}.pt")
                torch.save({"x": x, "y": y}, inputs)
                elements = batch * n * n
                for values in ("benign", "-C/eps"):
                    # The argument, its cost and one temporary of the same size.
                    if 12 * elements > memory_limit:
                        print(
                            f"| {n} | {batch} | floor: torch.logsumexp ({values}) | 200 half | - | - | - | - | - "
                            f"| skipped: est. {12 * elements / 2**30:.1f} GB |"
                        )
                        continue
                    seconds = floor_seconds(x, y, values == "-C/eps", device)
                    print(
                        f"| {n} | {batch} | floor: torch.logsumexp ({values}) | 200 half | {seconds:.2f} | - | - "
                        f"| - | - | |",
                        flush=True,
                    )
                for method in args.backends:
                    reason = method_available(method)
                    if reason is not None:
                        print(f"| {n} | {batch} | {method} | - | - | - | - | - | - | skipped: {reason} |")
                        continue
                    attempts = [method]
                    estimate = rates.get(method, TIME_MODEL[method]) * work(method, batch, n) * args.iters
                    if method == "online" and estimate > args.time_limit:
                        attempts = ["online-memory"]
                    for attempt in attempts:
                        count = 1 if attempt == "online-memory" else args.iters
                        estimate = rates.get(attempt, TIME_MODEL[attempt]) * work(attempt, batch, n) * count
                        need = MEMORY_MODEL[attempt] * elements
                        label = "online (memory only)" if attempt == "online-memory" else attempt
                        if attempt == "online-memory":
                            estimate += 2e-10 * work(attempt, batch, n)  # the moments of forward and backward
                        if estimate > args.time_limit:
                            print(
                                f"| {n} | {batch} | {label} | {count} | - | - | - | - | - | skipped: est. "
                                f"{estimate:.0f} s |",
                                flush=True,
                            )
                            continue
                        if need > memory_limit:
                            print(
                                f"| {n} | {batch} | {label} | {count} | - | - | - | - | - | skipped: est. "
                                f"{need / 2**30:.1f} GB |",
                                flush=True,
                            )
                            continue
                        outcome = run_cell(attempt, inputs, args.iters, args, 1.5 * max(args.time_limit, estimate))
                        if "seconds" not in outcome:
                            print(f"| {n} | {batch} | {label} | {count} | - | - | - | - | - | {outcome['note']} |")
                            continue
                        if attempt != "online-memory":
                            rates[attempt] = outcome["seconds"] / (work(attempt, batch, n) * count)
                        error, cosine = accuracy(outcome, ref) if attempt != "online-memory" else ("-", "-")
                        versus, note = "-", ""
                        if emd is not None and attempt != "online-memory":
                            ratios = outcome["value"] / emd[:batch]
                            versus = f"{ratios.mean().item():.3f} (min {ratios.min().item():.3f})"
                            note = f"{int((ratios >= 0.99).sum())} of {batch} items >= 0.99 of EMD"
                        seconds = f"{outcome['seconds']:.2f}" if attempt != "online-memory" else "(n/a)"
                        print(
                            f"| {n} | {batch} | {label} | {outcome['iters']} | {seconds} | "
                            f"{outcome['peak_mb']:.0f} | {error} | {cosine} | {versus} | {note} |",
                            flush=True,
                        )
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
