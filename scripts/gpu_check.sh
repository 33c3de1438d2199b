#!/usr/bin/env bash
# Issue 7's GPU check as one prepared run (sized for under 8 minutes on one H100): the Sinkhorn engines on CUDA,
# dense 53,248-point clouds at B = 12 included, a short training-throughput run at 640x192, batch 12, bf16, and
# the same monodepth2 step with train.compile=true (torch.compile of both networks; its first steps compile).
#
#   bash scripts/gpu_check.sh            # tables on stdout and in $OUT (or gpu_results/)
#
# Needs PyTorch with CUDA, numpy, scipy and PyYAML (POT, GeomLoss and KeOps are optional: their rows and the
# "vs EMD" column are skipped without them). The float64 references are read from data/bench_wcl_cache when
# present (carry it), else computed within --reference_limit.
set -u -o pipefail
cd "$(dirname "$0")/.."
out=${OUT:-gpu_results}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>&1 | tee "$out/gpu.txt"
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda, torch.cuda.get_device_name(0))" \
    2>&1 | tee -a "$out/gpu.txt"
timeout 220 python scripts/bench_wcl.py --device cuda --threads 4 --sizes 832 3328 13312 53248 --batches 12 \
    --backends unrolled online online-full online-anneal --time_limit 30 --reference_limit 20 \
    2>&1 | tee "$out/bench_wcl_cuda.md"
timeout 60 python scripts/bench_wcl.py --device cuda --threads 4 --loss_call --batches 12 \
    --backends unrolled envelope online 2>&1 | tee "$out/bench_wcl_loss_call_cuda.md"
# First use generates the synthetic training data (about 30 s on 2 CPU cores).
timeout 140 python scripts/bench_train.py --device cuda --amp bf16 --configs monodepth2 monodepth2_wcl \
    --wcl_backends online --batch_size 12 --steps 8 --warmup 3 --loader_batches 5 \
    2>&1 | tee "$out/bench_train_cuda.md"
# The compiled path (slower than eager on the 2-core CPU; unmeasured on CUDA): warm-up steps absorb the compilation.
timeout 100 python scripts/bench_train.py --device cuda --amp bf16 --configs monodepth2 --batch_size 12 --steps 8 \
    --warmup 4 --no_loader --overrides train.compile=true 2>&1 | tee "$out/bench_train_cuda_compiled.md"
