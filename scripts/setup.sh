#!/usr/bin/env bash
# Create .venv and install physmodpo into it (idempotent). CPU only; nothing is downloaded at run time.
#   bash scripts/setup.sh          the package and its command line
#   bash scripts/setup.sh --test   also pytest and the example third-party plugin
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
# torch first, pinned to the CPU wheel: anything that pulls torch in later must find it satisfied,
# or pip fetches a multi-GB CUDA build.
python -m pip install --quiet torch==2.13.0
if [ "${1:-}" = "--test" ]; then
  python -m pip install --quiet -e ".[test]"
  python -m pip install --quiet --no-deps ./examples/physmodpo-example-reward
else
  python -m pip install --quiet -e .
fi
# the whole-body controller's numba kernels, compiled once here (cached beside their source, ~20 s)
python -c "from physmodpo_plugins.trackers._wbc_kernels import warm_up; warm_up()"
python -c "import physmodpo_core, torch; print('physmodpo', physmodpo_core.__version__, '| torch', torch.__version__)"
