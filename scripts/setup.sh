#!/usr/bin/env bash
# Set-up for a fresh Debian 12 (bookworm) or 13 (trixie) machine, run as root.
# Idempotent: installs only what is missing; a second run takes a second or two.
# The README, `make`, CI and the Dockerfile all run exactly this script.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${FSI_VENV:-.venv}

pkgs=(python3-dolfinx python3-petsc4py python3-mpi4py python3-ufl python3-basix python3-ffcx
      python3-gmsh python3-meshio python3-mpi4py-fft python3-matplotlib python3-scipy
      python3-numpy python3-venv python3-pip python3-setuptools python3-wheel
      python3-pytest python3-hypothesis python3-h5py python3-dev openmpi-bin make git g++)
. /etc/os-release
# Debian 13 ships no python3-pyfftw: there pip brings it into the venv below.
[ "${VERSION_CODENAME:-}" = bookworm ] && pkgs+=(python3-pyfftw)

missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  [ "$(id -u)" = 0 ] || { echo "setup: installing packages needs root (or install them yourself)" >&2; exit 1; }
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

stamp="$VENV/.fsi-setup"
want=$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -c1-16)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && "$VENV/bin/python" -c "import fsi, pyfftw, dolfinx" 2>/dev/null; then
  exit 0
fi
# The Debian packages live in /usr/bin/python3's site-packages; the venv sees them.
[ -x "$VENV/bin/python" ] || /usr/bin/python3 -m venv --system-site-packages "$VENV"
"$VENV/bin/python" -c "import pyfftw" 2>/dev/null || "$VENV/bin/pip" install -q pyfftw
# No build isolation: setuptools comes from Debian, so an offline re-install works.
"$VENV/bin/pip" install -q --no-build-isolation -e ".[test]"
"$VENV/bin/python" -c "import fsi, pyfftw, dolfinx; print('setup: fsi', fsi.__version__, 'on dolfinx', dolfinx.__version__)"
echo "$want" > "$stamp"
