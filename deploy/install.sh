#!/usr/bin/env bash
# Builds navcam for the Raspberry Pi and installs it over ssh: the binary, the models, the
# config and the link key, the udev rules for the cameras and a systemd unit with a watchdog.
#
#   deploy/install.sh --host pi@navcam.local [--key navcam.key] [--config navcam.toml]
#                     [--target aarch64-unknown-linux-gnu] [--no-build] [--cross] [--no-start]
#
# Builds with plain cargo and Debian's cross gcc by default (see .cargo/config.toml), or with
# `cross` (Docker/Podman, CROSS_CONFIG=cross.toml) when --cross is given.
set -euo pipefail
cd "$(dirname "$0")/.."

host=""
key=""
config=""
target="aarch64-unknown-linux-gnu"
build=1
use_cross=0
start=1
while [ $# -gt 0 ]; do
    case "$1" in
        --host) host="$2"; shift 2 ;;
        --key) key="$2"; shift 2 ;;
        --config) config="$2"; shift 2 ;;
        --target) target="$2"; shift 2 ;;
        --no-build) build=0; shift ;;
        --cross) use_cross=1; shift ;;
        --no-start) start=0; shift ;;
        -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
        *) echo "install.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
[ -n "$host" ] || { echo "install.sh: --host USER@PI is required" >&2; exit 2; }

if [ "$build" = 1 ]; then
    if [ "$use_cross" = 1 ]; then
        CROSS_CONFIG=cross.toml cross build --release --target "$target" --features pi
    else
        cargo build --release --target "$target" --features pi
    fi
fi
bin="target/$target/release/navcam"
[ -x "$bin" ] || { echo "install.sh: $bin not found (build first)" >&2; exit 1; }

if [ -z "$key" ]; then
    key="navcam.key"
    if [ ! -f "$key" ]; then
        echo "install.sh: no --key given; creating $key (copy it to Pepper's bridge too)"
        umask 077
        "target/debug/navcam" keygen > "$key" 2>/dev/null || cargo run -q -- keygen > "$key"
    fi
fi
[ -n "$config" ] || config="deploy/navcam.toml"

stage=$(mktemp -d)
trap 'rm -rf "$stage"' EXIT
mkdir -p "$stage/bin" "$stage/models"
cp "$bin" "$stage/bin/navcam"
cp models/*.onnx models/*.json "$stage/models/" 2>/dev/null || true
cp models/README.md "$stage/models/" 2>/dev/null || true
cp README.md "$stage/"
cp "$config" "$stage/navcam.toml"
cp "$key" "$stage/navcam.key"
cp deploy/systemd/navcam.service deploy/udev/99-navcam.rules "$stage/"

echo "copying to $host ..."
ssh "$host" 'rm -rf /tmp/navcam-install && mkdir -p /tmp/navcam-install'
scp -q -r "$stage"/. "$host:/tmp/navcam-install/"
ssh "$host" sudo bash -s -- "$start" <<'REMOTE'
set -euo pipefail
start="$1"
src=/tmp/navcam-install
id navcam >/dev/null 2>&1 || useradd --system --home /var/lib/navcam --shell /usr/sbin/nologin navcam
getent group gpio >/dev/null && usermod -aG gpio navcam || true
usermod -aG video navcam
install -d -o root -g root /opt/navcam /opt/navcam/bin /opt/navcam/models /etc/navcam
install -d -o navcam -g navcam /var/lib/navcam
install -m 0755 "$src/bin/navcam" /opt/navcam/bin/navcam
cp -r "$src/models/." /opt/navcam/models/
install -m 0644 "$src/README.md" /opt/navcam/README.md
[ -f /etc/navcam/navcam.toml ] || install -m 0644 "$src/navcam.toml" /etc/navcam/navcam.toml
install -m 0600 -o navcam -g navcam "$src/navcam.key" /etc/navcam/navcam.key
install -m 0644 "$src/99-navcam.rules" /etc/udev/rules.d/99-navcam.rules
install -m 0644 "$src/navcam.service" /etc/systemd/system/navcam.service
udevadm control --reload-rules && udevadm trigger --subsystem-match=video4linux || true
systemctl daemon-reload
systemctl enable navcam.service
if [ "$start" = 1 ]; then systemctl restart navcam.service; fi
rm -rf "$src"
/opt/navcam/bin/navcam --version
REMOTE
echo "installed. Check with: ssh $host '/opt/navcam/bin/navcam doctor --config /etc/navcam/navcam.toml; journalctl -u navcam -f'"
