#!/usr/bin/env bash
# Removes what deploy/install.sh installed: stops and disables the units, removes binaries,
# units and the ONNX Runtime copy. Config (/etc/bilateral), models and episodes
# (/var/lib/bilateral) and the `bilateral` user stay unless --purge is given.
# DESTDIR works as for install.sh.
set -euo pipefail
root="${DESTDIR:-}"
purge=false
[[ "${1:-}" == "--purge" ]] && purge=true
if [[ -z "$root" ]]; then
  [[ $EUID -eq 0 ]] || { echo "error: run as root (or set DESTDIR)" >&2; exit 2; }
  systemctl disable --now bilateral.target 2>/dev/null || true
  for s in device control inference logger bridge; do systemctl disable --now "bilateral-$s.service" 2>/dev/null || true; done
fi
rm -f "$root"/etc/systemd/system/bilateral-{device,control,inference,logger,bridge}.service "$root/etc/systemd/system/bilateral.target"
rm -rf "$root/opt/bilateral"
if $purge; then
  rm -rf "$root/etc/bilateral" "$root/var/lib/bilateral"
  [[ -z "$root" ]] && { userdel bilateral 2>/dev/null || true; }
fi
[[ -z "$root" ]] && systemctl daemon-reload
echo "uninstalled"
