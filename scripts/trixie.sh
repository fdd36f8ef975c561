#!/usr/bin/env bash
# Run a command in a Debian 13 (trixie, dolfinx 0.9) root, for checking the project there.
#
#   scripts/trixie.sh [DIR] [COMMAND...]      (as root; DIR defaults to /work/trixie)
#   scripts/trixie.sh /work/trixie make test  (what `make test-trixie` runs; also the default)
#   scripts/trixie.sh /work/trixie bash       (a shell inside)
#
# The first run builds a minbase root at DIR with debootstrap (~30 s), from the Debian
# mirror this machine's apt already uses; later runs reuse it. The repo is bind-mounted
# at /fsi, so edits show up inside at once; the venv inside is /opt/fsi-venv (FSI_VENV),
# separate from the host's .venv. `make test` inside runs scripts/setup.sh first, which
# installs the Debian 13 packages on its first run (1-3 min) and takes ~1 s after that.
# Mounts live in a private mount namespace: they vanish when the command ends, and
# several runs at once do not disturb each other.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
root=${1:-/work/trixie}
[ $# -gt 0 ] && shift
[ $# -gt 0 ] || set -- make test
[ "$(id -u)" = 0 ] || { echo "trixie.sh: needs root (debootstrap, mount, chroot)" >&2; exit 1; }
case $root in /*) ;; *) root=$PWD/$root ;; esac

# Re-run inside a private mount namespace (mounts then cannot leak or be shared).
if [ -z "${FSI_TRIXIE_NS:-}" ]; then
  FSI_TRIXIE_NS=1 exec unshare --mount --propagation private -- bash "$0" "$root" "$@"
fi

# The Debian mirror (and security mirror) this machine's apt uses; TRIXIE_MIRROR overrides.
apt_uris() {  # print every URI named in apt's sources
  cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null |
    awk '$1=="deb" { for (i=2;i<=NF;i++) if ($i ~ /^[a-z+]+:\/\//) { print $i; break } }'
  cat /etc/apt/sources.list.d/*.sources 2>/dev/null | awk '$1=="URIs:" { for (i=2;i<=NF;i++) print $i }'
}
mirror=${TRIXIE_MIRROR:-$(apt_uris | grep -E '/debian/?$' | head -n1)}
security=${TRIXIE_SECURITY_MIRROR:-$(apt_uris | grep -E '/debian-security/?$' | head -n1)}
[ -n "$mirror" ] || { echo "trixie.sh: no Debian mirror in apt's sources; set TRIXIE_MIRROR" >&2; exit 1; }

if [ ! -f "$root/.fsi-root" ]; then
  echo "trixie.sh: building a Debian 13 root at $root from $mirror"
  rm -rf "$root.partial"
  command -v debootstrap >/dev/null || { apt-get update -qq && apt-get install -y -qq debootstrap; }
  debootstrap --variant=minbase --include=ca-certificates,make,bash \
    trixie "$root.partial" "$mirror"
  {
    echo "deb $mirror trixie main"
    echo "deb $mirror trixie-updates main"
    [ -z "$security" ] || echo "deb $security trixie-security main"
  } > "$root.partial/etc/apt/sources.list"
  mkdir -p "$root.partial/fsi"
  touch "$root.partial/.fsi-root"
  mv "$root.partial" "$root"
fi

# What the network needs inside: DNS, this machine's apt proxy and pip settings.
cp -L /etc/resolv.conf "$root/etc/resolv.conf"
for f in /etc/apt/apt.conf.d/*; do
  grep -qi 'Acquire::.*proxy' "$f" 2>/dev/null && cp "$f" "$root/etc/apt/apt.conf.d/"
done
[ -f /etc/pip.conf ] && cp /etc/pip.conf "$root/etc/pip.conf"
# This machine's trusted CAs (an HTTPS-inspecting egress proxy has its CA only there).
hostca=/etc/ssl/certs/ca-certificates.crt
[ -f "$hostca" ] && cp "$hostca" "$root/etc/ssl/certs/host-ca-certificates.crt"

mount -t proc proc "$root/proc"
mount -t sysfs sys "$root/sys"
mount --bind /dev "$root/dev"
mount --bind /dev/pts "$root/dev/pts"
# Open MPI's shared-memory transport, its own: the host's Open MPI (another version) and the
# segments its killed runs leave behind stay out of it.
mount -t tmpfs -o mode=1777 tmpfs "$root/dev/shm"
mount --bind "$repo" "$root/fsi"
cleanup() {
  for m in fsi dev/shm dev/pts dev sys proc; do umount -l "$root/$m" 2>/dev/null || true; done
}
trap cleanup EXIT

env=(HOME=/root USER=root LOGNAME=root SHELL=/bin/bash LANG=C.UTF-8 TERM="${TERM:-dumb}"
     PATH=/opt/fsi-venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
     FSI_VENV=/opt/fsi-venv
     OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
     OMPI_MCA_btl=^tcp)  # one machine: shared memory only (TCP only warns about interfaces here)
# Index and proxy settings pass through; host paths (find-links, constraints) do not exist inside.
for v in PIP_INDEX_URL PIP_EXTRA_INDEX_URL PIP_TRUSTED_HOST PIP_DEFAULT_TIMEOUT \
         PIP_DISABLE_PIP_VERSION_CHECK http_proxy https_proxy no_proxy HTTP_PROXY HTTPS_PROXY NO_PROXY; do
  [ -n "${!v:-}" ] && env+=("$v=${!v}")
done
[ -f "$hostca" ] && env+=(PIP_CERT=/etc/ssl/certs/host-ca-certificates.crt
                          SSL_CERT_FILE=/etc/ssl/certs/host-ca-certificates.crt
                          REQUESTS_CA_BUNDLE=/etc/ssl/certs/host-ca-certificates.crt)
set +e
chroot "$root" /usr/bin/env -i "${env[@]}" /bin/bash -c 'cd /fsi && exec "$@"' trixie.sh "$@"
rc=$?
cleanup
exit $rc
