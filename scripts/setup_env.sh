#!/usr/bin/env bash
# Create (on first use) or refresh the project's virtual environment in .venv, then run the given
# command inside it:   bash scripts/setup_env.sh python -m pytest
#
# - PyTorch: without a GPU (no `nvidia-smi`), the CPU build is installed; with one, PyPI's default
#   (CUDA) build. Set NSRL_TORCH=cpu or NSRL_TORCH=cuda to choose yourself, or NSRL_TORCH=skip to keep
#   whatever torch the environment already has.
# - MuJoCo's offscreen rendering without a display uses OSMesa: Debian's libosmesa6 is installed when
#   missing and apt-get is usable (root); elsewhere install it yourself for scripts/render.py.
# - The environment is refreshed whenever pyproject.toml changes.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${NSRL_VENV:-$root/.venv}"
py="${PYTHON:-python3}"
torch_spec="torch>=2.5,<2.15"
torch_cpu_pin="2.13.0"

log() { echo "[setup_env] $*" >&2; }

# An install that runs out of disk fails deep inside pip ("No space left on device"); say so first.
# The full environment takes about 1.7 GB in .venv (0.75 GB of it PyTorch), and pip needs room for its downloads.
need_space() {  # need_space <MB>
  local dir mb
  for dir in "$(dirname "$venv")" "${TMPDIR:-/tmp}"; do
    mb="$(df -Pm "$dir" 2>/dev/null | awk 'NR == 2 {print $4}')"
    if [ -n "$mb" ] && [ "$mb" -lt "$1" ]; then
      log "only ${mb} MB free in $dir; setting up the environment needs about $1 MB there."
      log "free some space, or set NSRL_VENV (the environment) and TMPDIR (pip's downloads) to another disk"
      exit 1
    fi
  done
}

if [ ! -x "$venv/bin/python" ]; then
  need_space 2000
  log "creating virtual environment in $venv"
  "$py" -m venv "$venv"
  "$venv/bin/python" -m pip install -q --upgrade pip >&2 || log "pip upgrade failed; continuing with the bundled pip"
fi
pip=("$venv/bin/python" -m pip install -q)

mode="${NSRL_TORCH:-auto}"
if [ "$mode" = auto ]; then
  if command -v nvidia-smi >/dev/null 2>&1; then mode=cuda; else mode=cpu; fi
fi
if ! "$venv/bin/python" -c "import torch" >/dev/null 2>&1; then
  case "$mode" in
    cpu)
      log "installing the CPU build of PyTorch"
      # A local CPU wheel of the pinned release is used where pip can see one; otherwise PyTorch's CPU index.
      "${pip[@]}" "torch==${torch_cpu_pin}+cpu" >&2 2>/dev/null \
        || "${pip[@]}" "torch==${torch_cpu_pin}" --only-binary=:all: --no-deps --index-url https://download.pytorch.org/whl/cpu >&2 \
        || "${pip[@]}" "$torch_spec" --index-url https://download.pytorch.org/whl/cpu >&2 ;;
    cuda) log "installing PyTorch (default build)"; "${pip[@]}" "$torch_spec" >&2 ;;
    skip) log "NSRL_TORCH=skip but torch is not importable"; exit 1 ;;
    *) log "unknown NSRL_TORCH=$mode (use auto, cpu, cuda or skip)"; exit 2 ;;
  esac
fi

stamp="$venv/.nullspace_rl-installed"
want="$(sha256sum "$root/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  need_space 1000
  log "installing nullspace_rl and its dependencies"
  "${pip[@]}" -e "$root[test,bench,video]" >&2
  echo "$want" > "$stamp"
fi

if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    log "installing libosmesa6 for offscreen rendering"
    (apt-get install -y -q libosmesa6 >/dev/null 2>&1 || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q libosmesa6 >/dev/null 2>&1; }) \
      || log "could not install libosmesa6; rendering will be unavailable"
  else
    log "libosmesa6 not found; install it for offscreen rendering (scripts/render.py)"
  fi
fi

export MUJOCO_GL="${MUJOCO_GL:-osmesa}"
export PATH="$venv/bin:$PATH"
cd "$root"
[ "$#" -gt 0 ] || exit 0
exec "$@"
