#!/usr/bin/env bash
# Make sure SAPIEN can find a Vulkan device. On a machine without a GPU that means Mesa's CPU
# driver (lavapipe) from Mesa >= 24.3: Debian 12 has it in bookworm-backports, Debian 13 in main.
# Prints what it does; does nothing when a usable driver is already installed.
set -euo pipefail

have_new_lavapipe() {
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
  [ -n "$v" ] && dpkg --compare-versions "$v" ge 24.3
}

if have_new_lavapipe || ls /usr/share/vulkan/icd.d/nvidia_icd*.json >/dev/null 2>&1; then
  exit 0
fi

. /etc/os-release 2>/dev/null || true
if [ "${ID:-}" != "debian" ]; then
  echo "singulate: SAPIEN needs a Vulkan driver with VK_KHR_external_semaphore_fd." >&2
  echo "  Install your GPU's Vulkan driver, or Mesa >= 24.3 (mesa-vulkan-drivers, libvulkan1)" >&2
  echo "  for CPU rendering, then run this again." >&2
  exit 1
fi

SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
echo "singulate: installing Mesa's CPU Vulkan driver (lavapipe) for SAPIEN rendering"
case "${VERSION_CODENAME:-}" in
  bookworm)
    if ! grep -rqs bookworm-backports /etc/apt/sources.list /etc/apt/sources.list.d/; then
      echo "deb http://deb.debian.org/debian bookworm-backports main" |
        $SUDO tee /etc/apt/sources.list.d/bookworm-backports.list >/dev/null
    fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq -t bookworm-backports \
      mesa-vulkan-drivers libvulkan1 >/dev/null
    ;;
  *)
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
    ;;
esac
have_new_lavapipe || { echo "singulate: Mesa >= 24.3 could not be installed" >&2; exit 1; }
