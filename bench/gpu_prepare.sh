#!/usr/bin/env bash
# Before bench/gpu_check.sh on a bare GPU machine (torch, lightning, torchmetrics, opencv, h5py,
# matplotlib are there; nothing can be installed from the network): copy the pure-Python packages
# it lacks (hydra, omegaconf, antlr4) from this checkout's venv into .gpu_site/ (git-ignored), which
# travels with the working tree (carry it) and which gpu_check.sh puts on PYTHONPATH.
#
#   bash bench/gpu_prepare.sh [python]      # default: .venv/bin/python
set -eu
cd "$(dirname "$0")/.."
PY=${1:-.venv/bin/python}
SITE=$("$PY" -c "import omegaconf, os; print(os.path.dirname(os.path.dirname(omegaconf.__file__)))")
rm -rf .gpu_site && mkdir -p .gpu_site
for package in hydra omegaconf antlr4; do
  cp -r "$SITE/$package" .gpu_site/
done
find .gpu_site -name __pycache__ -prune -exec rm -rf {} +
du -sh .gpu_site
