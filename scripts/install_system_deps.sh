#!/usr/bin/env bash
# System packages MoveBench needs (SPEC §8): a Vulkan driver that SAPIEN accepts.
#
# ManiSkill 3 / SAPIEN 3 open a Vulkan device even for state-only observations.
# On Debian 12 (bookworm) the stock Mesa 22.3 lavapipe (CPU Vulkan) lacks an
# extension SAPIEN needs, so we install Mesa >= 25 from the official
# `bookworm-backports` suite. Idempotent: when a lavapipe ICD from Mesa >= 25 is
# already installed this script does nothing apt-related (fast no-op).
#
# Usage: run as root (or with passwordless sudo) on Debian 12.
#   bash scripts/install_system_deps.sh               install if missing
#   bash scripts/install_system_deps.sh --verify PY   also render one frame on the CPU
#                                                     with PY's SAPIEN (after pip install)
#   MOVEBENCH_SKIP_SYSTEM_DEPS=1  skip the install (e.g. a non-Debian machine whose
#                                 Vulkan driver you manage yourself).
set -euo pipefail

MESA_MIN_MAJOR=25
ICD_DIR=/usr/share/vulkan/icd.d
BACKPORTS_FILE=/etc/apt/sources.list.d/bookworm-backports.sources
PACKAGES=(mesa-vulkan-drivers libvulkan1 libegl1 libgl1 libglx-mesa0 libegl-mesa0)

VERIFY_PY=""
if [ "${1:-}" = "--verify" ]; then
    VERIFY_PY=${2:?"--verify needs the python that has sapien installed"}
fi

log() { echo "[install_system_deps] $*"; }

# Render a red box with SAPIEN's CPU (lavapipe) renderer, the path ManiSkill takes with
# render_backend="cpu"; fails loudly when the Vulkan driver is unusable.
verify_render() {
    [ -n "$VERIFY_PY" ] || return 0
    log "verifying a SAPIEN CPU render with $VERIFY_PY"
    "$VERIFY_PY" - <<'PY'
import sapien

scene = sapien.Scene(
    [sapien.physx.PhysxCpuSystem(), sapien.render.RenderSystem(sapien.Device("cpu"))]
)
scene.set_ambient_light([0.6, 0.6, 0.6])
builder = scene.create_actor_builder()
builder.add_box_visual(half_size=[0.1, 0.1, 0.1], material=[1.0, 0.0, 0.0])
builder.build_kinematic(name="box")
cam = scene.add_camera("check", 32, 32, 1.0, 0.01, 10.0)
cam.set_local_pose(sapien.Pose([-1.0, 0.0, 0.0]))
scene.update_render()
cam.take_picture()
r, g, b = cam.get_picture("Color")[16, 16, :3]
if not (r > 0.5 and g < 0.1 and b < 0.1):
    raise SystemExit(f"SAPIEN CPU render gave {(r, g, b)} at the centre, expected red")
print("[install_system_deps] SAPIEN CPU render OK")
PY
}

if [ "${MOVEBENCH_SKIP_SYSTEM_DEPS:-0}" = "1" ]; then
    log "MOVEBENCH_SKIP_SYSTEM_DEPS=1: skipping the install"
    verify_render
    exit 0
fi

# Installed version of a Debian package ('' when absent).
pkg_version() {
    dpkg-query -W -f='${Status} ${Version}\n' "$1" 2>/dev/null |
        awk '$3 == "installed" {print $4}'
}

lavapipe_ok() {
    local v
    v=$(pkg_version mesa-vulkan-drivers)
    [ -n "$v" ] || return 1
    [ -n "$(pkg_version libvulkan1)" ] || return 1
    ls "$ICD_DIR"/lvp_icd*.json >/dev/null 2>&1 || return 1
    # Debian versions look like 25.0.7-2~bpo12+1 or 22.3.6-1+deb12u1.
    [ "${v%%.*}" -ge "$MESA_MIN_MAJOR" ] 2>/dev/null
}

if lavapipe_ok; then
    log "Mesa $(pkg_version mesa-vulkan-drivers) lavapipe present: nothing to install"
    verify_render
    exit 0
fi

if [ ! -r /etc/debian_version ] || ! grep -q '^12' /etc/debian_version; then
    log "not Debian 12: install a Vulkan driver (Mesa >= $MESA_MIN_MAJOR lavapipe or a GPU" >&2
    log "driver) yourself, then set MOVEBENCH_SKIP_SYSTEM_DEPS=1" >&2
    exit 1
fi

SUDO=()
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then
        SUDO=(sudo)
    else
        log "needs root to install ${PACKAGES[*]} from bookworm-backports" >&2
        exit 1
    fi
fi

if ! grep -rqs 'bookworm-backports' /etc/apt/sources.list /etc/apt/sources.list.d/; then
    log "adding the bookworm-backports suite ($BACKPORTS_FILE)"
    "${SUDO[@]}" tee "$BACKPORTS_FILE" >/dev/null <<'EOF'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
fi

log "installing ${PACKAGES[*]} from bookworm-backports"
"${SUDO[@]}" apt-get update -qq
"${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
    --no-install-recommends -t bookworm-backports "${PACKAGES[@]}"

if ! lavapipe_ok; then
    log "Mesa >= $MESA_MIN_MAJOR lavapipe still missing after install" >&2
    exit 1
fi
log "installed Mesa $(pkg_version mesa-vulkan-drivers) lavapipe"
verify_render
