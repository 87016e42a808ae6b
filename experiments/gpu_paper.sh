#!/usr/bin/env bash
# experiments/gpu_paper.sh [PYTHON]
#
# On a machine with an NVIDIA GPU: the paper profile's training throughput, within 10 minutes.
#   1. checks that there is a GPU (nvidia-smi) and that jax sees it, installing ".[cuda]"
#      (jax's CUDA 12 plugin) into the current environment when it does not;
#   2. `jaxtrail reproduce --config paper --estimate-epoch`: a few timed SGD and extraction
#      steps at the paper profile's sizes (AlexNet, batch 64, 224x224) on the CPU and on the
#      GPU, the projected time of each stage beside the papers' 60 h on a K80, then one whole
#      epoch of the ground classifier (15,120 random 224x224 images, checkpoint included) on the
#      GPU: its images per second and the projected 90-epoch time.
# Nothing is rendered or kept. Exits 2, saying why, on a machine without a usable GPU.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${1:-python}
LIMIT_S=${GPU_PAPER_LIMIT_S:-600}

fail() { echo "gpu_paper.sh: $*" >&2; exit 2; }

command -v nvidia-smi >/dev/null 2>&1 || fail "no nvidia-smi: this machine has no NVIDIA GPU (or no driver); nothing run"
nvidia-smi -L >/dev/null 2>&1 || fail "nvidia-smi finds no GPU: $(nvidia-smi -L 2>&1 | head -1)"
nvidia-smi -L

jax_sees_gpu() {
    "$PYTHON" - <<'PY' 2>/dev/null
import sys
import jax
sys.exit(0 if any(d.platform == "gpu" for d in jax.devices()) else 1)
PY
}

if ! jax_sees_gpu; then
    echo "gpu_paper.sh: jax sees no GPU; installing .[cuda] (jax[cuda12]) into $("$PYTHON" -c 'import sys; print(sys.prefix)')"
    "$PYTHON" -m pip install -e ".[cuda]" || fail "pip install -e '.[cuda]' failed (no network? install jax[cuda12] by hand)"
    jax_sees_gpu || fail "jax still sees no GPU after installing jax[cuda12]: $("$PYTHON" -c 'import jax; print(jax.devices())' 2>&1 | tail -1)"
fi
"$PYTHON" -c 'import jax; print("jax", jax.__version__, jax.devices())'

start=$(date +%s)
timeout "$LIMIT_S" "$PYTHON" -m jaxtrail reproduce --config paper --estimate-epoch \
    || fail "the estimate stopped (exit $?; 124: over the ${LIMIT_S} s limit)"
echo "gpu_paper.sh: done in $(( $(date +%s) - start )) s"
