#!/usr/bin/env bash
# Creates .venv at the repository root with Python >= 3.12 and installs robodesc with its dev tools.
# Idempotent; `make setup` runs it when pyproject.toml changes.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=$(bash scripts/find_python.sh)
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $PY"
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
echo "setup: installing robodesc and dependencies (first time: several minutes, ~6.5 GB)"
.venv/bin/python -m pip install -q -e '.[dev]'
# robosuite depends on opencv-python; the project uses the headless build only (no GUI libraries needed).
if .venv/bin/python -m pip show -q opencv-python >/dev/null 2>&1; then
  .venv/bin/python -m pip uninstall -q -y opencv-python
  .venv/bin/python -m pip install -q --force-reinstall --no-deps opencv-python-headless
fi
# torchcodec needs FFmpeg's shared libraries; without them lerobot falls back to pyav (robodesc selects pyav
# itself then). Install them where we can (root with apt), otherwise carry on with pyav.
if ! ldconfig -p 2>/dev/null | grep -q 'libavcodec.so.59'; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "setup: installing FFmpeg shared libraries for torchcodec (apt)"
    (apt-get update -qq && apt-get install -y -qq --no-install-recommends libavutil57 libavcodec59 \
      libavformat59 libavdevice59 libavfilter8 libswscale6 libswresample4) >/dev/null 2>&1 \
      || echo "setup: could not install FFmpeg libraries; video decoding will use pyav"
  else
    echo "setup: FFmpeg shared libraries absent; video decoding will use pyav"
  fi
fi
.venv/bin/python - <<'PY'
import importlib.metadata as md
names = {d.metadata["Name"].lower() for d in md.distributions()}
assert "opencv-python" not in names, "opencv-python is still installed beside opencv-python-headless"
print("setup: ok (python", __import__("sys").version.split()[0] + ")")
PY
