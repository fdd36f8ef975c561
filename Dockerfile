# fsi in a container: a thin wrapper around scripts/setup.sh (the README's set-up).
#   docker build -t fsi .
#   docker run --rm fsi mpirun -n 2 fsi run CASE.toml -o out   (or: fsi study collagen -o results/collagen)
#   docker run --rm -v "$PWD/results:/fsi/results" fsi fsi study collagen -o results/collagen
#   docker run --rm fsi make test
# Base: Debian 12 (bookworm, dolfinx 0.5.2), the release CI tests on; pinned to the dated
# image of 2025-05-20, the Debian snapshot the CI machine itself is built from. Debian 13
# (debian:trixie-*, dolfinx 0.9) works too: scripts/setup.sh handles both, and on 13 it
# fetches pyfftw from PyPI, so the build then needs network access to PyPI.
FROM debian:bookworm-20250520-slim

ENV FSI_VENV=/opt/fsi-venv \
    PATH=/opt/fsi-venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    LANG=C.UTF-8 \
    OMPI_ALLOW_RUN_AS_ROOT=1 \
    OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 \
    OMPI_MCA_rmaps_base_oversubscribe=1

WORKDIR /fsi
COPY . /fsi
RUN bash scripts/setup.sh && rm -rf /var/lib/apt/lists/* /root/.cache/pip

CMD ["fsi", "--help"]
