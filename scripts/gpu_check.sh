#!/usr/bin/env bash
# The GPU check as one prepared run, for one H100-class GPU in under 8 minutes (the timeouts below add up to 465 s;
# data generation, the first use of each section, is inside them):
#
#   1. the Sinkhorn engines on CUDA (bench_wcl.py), dense 53,248-point clouds at B = 12 included: every row says
#      whether its float64 reference exists ("no ref." otherwise) and the warm-up covers the truncated path's
#      first-use compilation;
#   2. one WCL loss call per backend on street depths;
#   3. training steps at 640x192, batch 12, float32 and bf16 (the networks in bf16, the losses in float32), then
#      the same monodepth2 step with train.compile=true, labelled compiled or eager (a fallback);
#   4. the input pipeline: a worker's ms per item at 640x192 from full-size JPEGs and from the prepared cache, and
#      the items/s of 8 and 16 workers;
#   5. real Trainer.train runs (gpu_train_check.py): monodepth2 and monodepth2_wcl, 200 steps, batch 12, 8
#      workers, prepared cache, validation and a checkpoint, float32 and bf16: images/s, GPU utilisation, host
#      syncs per step (torch.cuda.set_sync_debug_mode) and peak GPU memory.
#
#   bash scripts/gpu_check.sh          # tables on stdout and in $OUT (or gpu_results/)
#   bash scripts/gpu_check.sh --dry    # every section on the CPU at a tiny size (the test suite runs this)
#
# Needs PyTorch with CUDA, numpy, scipy and PyYAML (POT, GeomLoss and KeOps are optional: their rows and the
# "vs EMD" column are skipped without them). float64 references are read from data/bench_wcl_cache when present
# (carry it), else computed within --reference_limit.
set -u -o pipefail
cd "$(dirname "$0")/.."
dry=0
if [ "${1:-}" = "--dry" ]; then
    dry=1
fi
out=${OUT:-gpu_results}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
status=0
# run SECONDS NAME COMMAND...: one section under a timeout, its output on stdout and in $out/NAME.md; a failed or
# timed-out section is reported and the next one runs.
run() {
    local limit=$1 name=$2
    shift 2
    echo "## $name (timeout ${limit} s)" | tee "$out/$name.md"
    timeout "$limit" "$@" 2>&1 | tee -a "$out/$name.md"
    local code=${PIPESTATUS[0]}
    if [ "$code" -ne 0 ]; then
        echo "section $name failed (exit $code; 124 = timeout)" | tee -a "$out/$name.md"
        status=1
    fi
}

if [ "$dry" = 1 ]; then
    # One tiny synthetic tree (64x192, made by the first section) serves every section.
    data=${GPU_CHECK_DATA:-$out/data}
    run 60 env python -c "import torch; print('torch', torch.__version__, 'dry run on the CPU')"
    run 120 bench_wcl python scripts/bench_wcl.py --device cpu --threads 1 --sizes 832 --batches 2 \
        --backends unrolled envelope --iters 10 --time_limit 20 --reference_limit 2 --cache "$data/bench_wcl_cache"
    run 120 bench_train python scripts/bench_train.py --device cpu --amp bf16 --configs monodepth2 \
        --wcl_backends --batch_size 2 --steps 1 --warmup 0 --no_loader --data "$data/kitti" \
        --synthetic 64x192x6 --overrides data.height=64 data.width=96
    run 120 bench_loader python scripts/bench_train.py --device cpu --loader_only --batch_size 2 \
        --loader_items 2 --loader_batches 1 --loader_workers 1 --loader_size 96x32 --loader_data "$data/kitti"
    # float32 only here: bf16 convolutions are ~10x slower than float32 on a CPU without bf16 units (the bf16
    # training loop has its own tests, tests/test_amp.py)
    run 300 train_runs python scripts/gpu_train_check.py --dry --configs monodepth2_wcl --amp none --data "$data/kitti"
    exit $status
fi

nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>&1 | tee "$out/gpu.txt"
run 20 env python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda, torch.cuda.get_device_name(0))"
run 90 bench_wcl_cuda python scripts/bench_wcl.py --device cuda --threads 4 --sizes 832 3328 13312 53248 \
    --batches 12 --backends unrolled online online-full online-anneal --time_limit 20 --reference_limit 15
run 35 bench_wcl_loss_call_cuda python scripts/bench_wcl.py --device cuda --threads 4 --loss_call --batches 12 \
    --backends unrolled envelope online
# The synthetic step data (192x624) is generated on first use.
run 60 bench_train_cuda python scripts/bench_train.py --device cuda --amp none --configs monodepth2 monodepth2_wcl \
    --wcl_backends online --batch_size 12 --steps 8 --warmup 3 --no_loader --overrides data.height=192 data.width=640
run 40 bench_train_cuda_bf16 python scripts/bench_train.py --device cuda --amp bf16 --configs monodepth2 \
    monodepth2_wcl --wcl_backends online --batch_size 12 --steps 8 --warmup 3 --no_loader \
    --overrides data.height=192 data.width=640
# Warm-up steps absorb the compilation; the mode column says whether it compiled or fell back to eager.
run 60 bench_train_cuda_compiled python scripts/bench_train.py --device cuda --amp bf16 --configs monodepth2 \
    --batch_size 12 --steps 8 --warmup 4 --no_loader --overrides train.compile=true data.height=192 data.width=640
run 40 bench_loader python scripts/bench_train.py --device cuda --loader_only --batch_size 12 --loader_workers 8 16
run 120 train_runs python scripts/gpu_train_check.py --configs monodepth2 monodepth2_wcl --amp none bf16 --steps 200 \
    --batch_size 12 --workers 8 --synthetic 375x1242x20
exit $status
