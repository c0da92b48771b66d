#!/usr/bin/env bash
# Install the Debian tools the emulated two-host link needs (halfcar_ros/graph/netns.py): `ip` and
# `tc` (iproute2) and `nft` (nftables).  Prints one line when it installs something, and one line
# when it cannot (not root, no apt-get, the install failed); it never fails the set-up: without
# the tools the namespace tests skip with a one-line reason (or fail, where
# HALFCAR_REQUIRE_NETNS=1, as in CI).
set -uo pipefail
missing=()
command -v ip >/dev/null 2>&1 && command -v tc >/dev/null 2>&1 || missing+=(iproute2)
command -v nft >/dev/null 2>&1 || missing+=(nftables)
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
  echo "[setup] warning: ${missing[*]} missing and not installable here (needs root and apt-get): the two-host link tests will skip" >&2
  exit 0
fi
echo "[setup] installing ${missing[*]} (Debian) for the emulated two-host link"
log=$(mktemp)
export DEBIAN_FRONTEND=noninteractive
if ! apt-get install -y --no-install-recommends "${missing[@]}" >"$log" 2>&1; then
  # the package lists may be missing or stale on a fresh machine
  apt-get update >>"$log" 2>&1
  if ! apt-get install -y --no-install-recommends "${missing[@]}" >>"$log" 2>&1; then
    echo "[setup] warning: apt-get install ${missing[*]} failed (last line: $(tail -n 1 "$log")): the two-host link tests will skip" >&2
    rm -f "$log"
    exit 0
  fi
fi
rm -f "$log"
