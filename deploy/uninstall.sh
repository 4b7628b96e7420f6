#!/usr/bin/env bash
# Removes what deploy/install.sh installed: stops and disables the units, removes binaries,
# units and the ONNX Runtime copy. Config (/etc/bilateral), models and episodes
# (/var/lib/bilateral) and the `bilateral` user stay unless --purge is given; --purge also
# removes the shared-memory files the services may have left (a service killed with SIGKILL
# cannot remove its own). DESTDIR works as for install.sh.
set -euo pipefail
root="${DESTDIR:-}"
purge=false
case "${1:-}" in
  "") ;;
  --purge) purge=true ;;
  *) echo "usage: uninstall.sh [--purge]" >&2; exit 2 ;;
esac
units=(bilateral.target)
for f in "$root"/etc/systemd/system/bilateral-*.service; do
  [[ -e "$f" ]] && units+=("$(basename "$f")")
done
if [[ -z "$root" ]]; then
  [[ $EUID -eq 0 ]] || { echo "error: run as root (or set DESTDIR)" >&2; exit 2; }
  # The target first: its units stop in order (device last).
  for u in "${units[@]}"; do systemctl disable --now "$u" 2>/dev/null || true; done
  systemctl reset-failed "${units[@]}" 2>/dev/null || true
fi
# The shared-memory prefix, read before the config may go (default "bilateral_").
prefix=$(sed -n 's/^prefix = "\(.*\)"$/\1/p' "$root/etc/bilateral/bilateral.toml" 2>/dev/null | head -n1)
prefix="${prefix:-bilateral_}"
for u in "${units[@]}"; do
  rm -f "$root/etc/systemd/system/$u" "$root"/etc/systemd/system/*.wants/"$u"
done
rm -rf "$root/opt/bilateral"
if $purge; then
  rm -rf "$root/etc/bilateral" "$root/var/lib/bilateral" "$root/etc/sysusers.d/bilateral.conf"
  # iceoryx2's files of the deployment's prefix (in /dev/shm and /tmp/iceoryx2).
  if [[ -n "$prefix" && "$prefix" != */* ]]; then
    rm -rf "$root"/dev/shm/"$prefix"* "$root"/tmp/iceoryx2/*/"$prefix"* "$root"/tmp/iceoryx2/"$prefix"*
    rmdir "$root"/tmp/iceoryx2/* "$root/tmp/iceoryx2" 2>/dev/null || true
  fi
  if [[ -z "$root" ]]; then
    userdel bilateral 2>/dev/null || true
  elif grep -q '^bilateral:' "$root/etc/passwd" 2>/dev/null; then
    userdel --root "$root" bilateral
  fi
fi
[[ -z "$root" ]] && systemctl daemon-reload
echo "uninstalled"
