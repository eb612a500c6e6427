#!/usr/bin/env bash
# The full PyBullet V104E protocol on a machine with one NVIDIA GPU, twice with the same seeds:
# prints each run's stage timings, and checks that the two developments froze the same models,
# calibrators, PCA, projection and routers (the seal covers them) and the same thresholds at the
# prices where no measured latency enters (λ = 0).
#
#   bash benchmarks/v104e_device.sh [PROTOCOL] [DEVICE] [WORKERS]
#   (defaults: audit/pybullet-v104e.toml cuda 16; output under $OUT, or a temporary directory)
#
# Deterministic settings: CUBLAS_WORKSPACE_CONFIG=:4096:8 (cuBLAS deterministic by contract, which
# turns on torch.use_deterministic_algorithms for encoding and training), cuDNN deterministic with
# benchmarking off, PYTHONHASHSEED=0, every seed from the protocol, one process and one GPU.
# What does not repeat: the latency ledger is measured, so latency.json — and with it every
# threshold priced at λ > 0, and therefore the seal's own digest — differs between any two runs;
# the script says so and compares the rest.
set -euo pipefail

protocol=${1:-audit/pybullet-v104e.toml}
device=${2:-cuda}
workers=${3:-16}
out=${OUT:-$(mktemp -d)}
export CUBLAS_WORKSPACE_CONFIG=:4096:8 PYTHONHASHSEED=0

python - <<'EOF'
import torch
print(f"torch {torch.__version__}, cuda available: {torch.cuda.is_available()}"
      + (f", {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else ""))
EOF

for k in 1 2; do
  start=$(date +%s)
  wmaudit -q run "$protocol" --out "$out/run$k" --device "$device" --workers "$workers"
  echo "run $k: $(( $(date +%s) - start )) s wall"
  # stage timings from the run log: seconds since the start when each stage finished
  grep -E "\] (develop|seal|audit|infer|report|release): (done|wrote)" "$out/run$k/run.log" \
    | sed -E 's/^[^[]*\[ *([0-9.]+)s\] ([a-z]+):.*/  \2 finished at \1 s/'
done

python - "$out/run1" "$out/run2" <<'EOF'
import json, sys
from pathlib import Path

one, two = (json.loads((Path(d) / "seal.json").read_text()) for d in sys.argv[1:3])
digest = [__import__("hashlib").sha256((Path(d) / "seal.json").read_bytes()).hexdigest() for d in sys.argv[1:3]]
artifacts = [{a["name"]: a["sha256"] for a in s["artifacts"]} for s in (one, two)]
measured = {"develop/latency.json", "develop/thresholds.json", "develop/develop.json"}
same = [n for n in artifacts[0] if n not in measured and artifacts[0][n] == artifacts[1].get(n)]
differ = [n for n in artifacts[0] if n not in measured and artifacts[0][n] != artifacts[1].get(n)]
free = [[(t["policy"], t["checkpoint"], t["threshold"]) for t in s["thresholds"] if t["price"] == 0.0] for s in (one, two)]
print(f"seal digests: {digest[0][:16]}… / {digest[1][:16]}… ({'equal' if digest[0] == digest[1] else 'differ: the latency ledger is measured'})")
print(f"frozen artifacts equal: {len(same)} of {len(same) + len(differ)}" + (f"; differ: {', '.join(differ)}" if differ else ""))
print(f"thresholds at λ = 0 equal: {free[0] == free[1]} ({len(free[0])} strings)")
sys.exit(0 if not differ and free[0] == free[1] else 1)
EOF
