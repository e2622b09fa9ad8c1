#!/bin/bash
# Builds the Debian 13 (trixie) chroot that bench/window_preview.py runs Blender 4.3 in: a real
# Blender window under Xvfb with mesa's software GL. Run as root on a Debian/Ubuntu host:
#
#     bash bench/window_chroot.sh [CHROOT_DIR]          # default /work/chroot-trixie
#
# It installs debootstrap on the host if missing, bootstraps trixie, installs blender (4.3.x),
# numpy, Xvfb, xdotool, ImageMagick and mesa, pip-installs embreex and xatlas for the system
# python3.13 that Debian's blender embeds, and bind-mounts this repository at /repo inside.
# Rerunning it skips the steps already done.
set -euo pipefail
CHROOT=${1:-/work/chroot-trixie}
REPO=$(cd "$(dirname "$0")/.." && pwd)
MIRROR=${MIRROR:-http://deb.debian.org/debian}

command -v debootstrap >/dev/null || { apt-get update -qq && apt-get install -y -qq debootstrap; }
if [ ! -x "$CHROOT/usr/bin/apt-get" ]; then
    debootstrap --variant=minbase trixie "$CHROOT" "$MIRROR"
fi
for d in proc sys dev dev/pts; do
    mountpoint -q "$CHROOT/$d" || mount --bind "/$d" "$CHROOT/$d"
done
mkdir -p "$CHROOT/repo"
mountpoint -q "$CHROOT/repo" || mount --bind "$REPO" "$CHROOT/repo"
# a git worktree's .git names the main repository's git directory: mount that at its own path, so
# git inside (the results' commit stamp) reads this checkout
COMMON=$(git -C "$REPO" rev-parse --path-format=absolute --git-common-dir 2>/dev/null || true)
if [ -n "$COMMON" ] && [ "$COMMON" != "$REPO/.git" ]; then
    mkdir -p "$CHROOT$COMMON"
    mountpoint -q "$CHROOT$COMMON" || mount --bind "$COMMON" "$CHROOT$COMMON"
fi
cp /etc/resolv.conf "$CHROOT/etc/resolv.conf"
# the host's own certificate authorities (a proxy's, say), so pip inside reaches PyPI as the host does
mkdir -p "$CHROOT/usr/local/share/ca-certificates"
cp /usr/local/share/ca-certificates/*.crt "$CHROOT/usr/local/share/ca-certificates/" 2>/dev/null || true

chroot "$CHROOT" /bin/bash -c '
set -e
export DEBIAN_FRONTEND=noninteractive
if ! command -v blender >/dev/null || ! command -v git >/dev/null; then
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends blender python3-numpy python3-pip \
        xvfb xauth xdotool imagemagick x11-apps libgl1-mesa-dri mesa-utils ca-certificates git
fi
update-ca-certificates >/dev/null
git config --global --add safe.directory "*"
python3 -c "import embreex, xatlas" 2>/dev/null || \
    pip install --break-system-packages embreex xatlas
blender --version | head -1
blender --background --factory-startup --python-expr \
    "import embreex, xatlas, numpy; print(\"deps import:\", embreex.__name__, xatlas.__name__, numpy.__version__)" \
    2>&1 | grep "deps import"
'
echo "chroot ready: $CHROOT (repository at /repo)"
