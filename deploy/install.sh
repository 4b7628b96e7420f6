#!/usr/bin/env bash
# Installs the runtime on a lab PC as systemd services (run as root from the repository root,
# after `bash deploy/setup.sh && cargo build --release --workspace --features bilateral-cli/full`):
#   binaries  -> /opt/bilateral/bin        ONNX Runtime -> /opt/bilateral/lib
#   units     -> /etc/systemd/system       config       -> /etc/bilateral/bilateral.{toml,env}
#   models    -> /var/lib/bilateral/models episodes     -> /var/lib/bilateral/episodes
# and a system user `bilateral` that runs every service (iceoryx2's shared memory is private
# to its user, so the operator runs `bilateral` commands as that user too: `sudo -u bilateral`).
# An existing config is kept. DESTDIR=/some/dir installs under that directory instead and does
# not call systemctl: into a plain staging directory only the files; into a system image (a root
# file system with an etc/passwd, e.g. one a container boots) also the user, created in the
# image's own etc/passwd by systemd-sysusers --root, with /var/lib/bilateral owned by it. The
# tests install both ways (tests/systemd.rs stages; tests/systemd_boot.rs boots the image).
# Undo with deploy/uninstall.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
root="${DESTDIR:-}"
bin=target/release
services=(device control inference logger bridge view)
for b in bilateral "${services[@]/#/bilateral-}"; do
  [[ -x "$bin/$b" ]] || { echo "error: $bin/$b missing: run 'cargo build --release --workspace --features bilateral-cli/full' first" >&2; exit 2; }
done
lib=$(ls target/onnxruntime/libonnxruntime.so.* 2>/dev/null | head -n1 || true)
[[ -n "$lib" ]] || { echo "error: ONNX Runtime missing: run 'bash deploy/setup.sh' first" >&2; exit 2; }
if [[ -z "$root" && $EUID -ne 0 ]]; then
  echo "error: run as root (or set DESTDIR to stage the files)" >&2; exit 2
fi

install -d "$root/opt/bilateral/bin" "$root/opt/bilateral/lib" "$root/etc/bilateral" \
  "$root/etc/systemd/system" "$root/var/lib/bilateral/models" "$root/var/lib/bilateral/episodes"
install -m 0755 "$bin/bilateral" "${services[@]/#/$bin/bilateral-}" "$root/opt/bilateral/bin/"
install -m 0644 "$lib" "$root/opt/bilateral/lib/"
install -m 0644 README.md "$root/opt/bilateral/README.md"
install -m 0644 deploy/systemd/*.service deploy/systemd/bilateral.target "$root/etc/systemd/system/"
install -m 0644 models/*.onnx models/*.md "$root/var/lib/bilateral/models/"
install -D -m 0644 deploy/sysusers.d/bilateral.conf "$root/etc/sysusers.d/bilateral.conf"

config="$root/etc/bilateral/bilateral.toml"
if [[ ! -e "$config" ]]; then
  {
    echo "# Written by deploy/install.sh: the defaults (the paper's tables, the simulated lab)"
    echo "# with the lab PC's paths, real-time priority 70 and the fast path (device on CPU 1,"
    echo "# control on CPU 0, as the units' CPUAffinity). Every key: tests/config/valid/defaults.toml."
    "$bin/bilateral" config | sed \
      -e 's|^episode_dir = .*|episode_dir = "/var/lib/bilateral/episodes"|' \
      -e 's|^model = ""|model = "/var/lib/bilateral/models/model2.onnx"|' \
      -e "s|^onnxruntime_library = \"\"|onnxruntime_library = \"/opt/bilateral/lib/$(basename "$lib")\"|" \
      -e 's|^realtime_priority = 0|realtime_priority = 70|' \
      -e 's|^wait = "event"|wait = "spin"\ndevice_cpu = 1\ncontrol_cpu = 0|'
  } > "$config"
  "$bin/bilateral" --config "$config" config > /dev/null
fi
env_file="$root/etc/bilateral/bilateral.env"
if [[ ! -e "$env_file" ]]; then
  cat > "$env_file" <<'ENV'
# Read by the bilateral-*.service units.
# Control mode: teleop, model1, model2 or hold (model1/model2 need a model of that kind).
BILATERAL_CONTROL_MODE=model2
# Device arguments: --nobody for autonomous runs on the simulator (nobody at the master),
# --angle DEG for the simulated ruler, --seed N.
BILATERAL_DEVICE_ARGS=--nobody --angle 15
ENV
fi

# The user: on this system, or in a system image under DESTDIR (not in a bare staging tree).
if [[ -z "$root" || -e "$root/etc/passwd" ]]; then
  if command -v systemd-sysusers >/dev/null; then
    systemd-sysusers ${root:+--root="$root"} "$root/etc/sysusers.d/bilateral.conf"
  elif [[ -z "$root" ]]; then
    id bilateral >/dev/null 2>&1 || useradd --system --home-dir /var/lib/bilateral --shell /usr/sbin/nologin bilateral
  else
    echo "error: systemd-sysusers is missing: it creates the bilateral user in $root" >&2; exit 2
  fi
  # Numeric ids from the target's own passwd (an image's user is unknown to this system).
  ids=$(awk -F: '$1 == "bilateral" { print $3 ":" $4 }' "$root/etc/passwd")
  [[ -n "$ids" ]] || { echo "error: no bilateral user in $root/etc/passwd" >&2; exit 3; }
  chown -R "$ids" "$root/var/lib/bilateral"
fi
if [[ -z "$root" ]]; then
  systemctl daemon-reload
  echo "installed; start with: systemctl enable --now bilateral.target"
else
  echo "installed under $root"
fi
