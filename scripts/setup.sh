#!/usr/bin/env bash
# Idempotent install of everything dip's build, demo and tests need on a fresh Debian 12 machine.
# Safe to run repeatedly; each step checks before it installs.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
for pkg in pkg-config; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: apt-get install ${need_apt[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need_apt[@]}"
fi
echo "setup: system packages ok"
