#!/usr/bin/env bash
# Builds the Debian package of the robot side (docs/install.md): the release binaries (unless
# --no-build), their manual pages and shell completions (each program's own clap definition,
# `--write-cli-docs`), then cargo deb with the assets of daemon/Cargo.toml. The last line on
# stdout is the .deb's path (under target/debian/).
#   deploy/package.sh [--no-build] [--no-deb]
# --no-deb stops after the manual pages and completions (deploy/install.sh uses that).
set -euo pipefail
cd "$(dirname "$0")/.."

# One version, so the package is the same wherever it is built.
CARGO_DEB_VERSION=3.6.2
# The packages whose binaries the package ships (daemon/Cargo.toml, assets).
PACKAGES=(daemon monitor replay identify tunnel plant-sim)
PROGRAMS=(balanced balanced-monitor balanced-log balanced-replay balanced-identify balanced-tunnel balanced-sim balanced-ros)

build=1 deb=1
for arg in "$@"; do
    case "$arg" in
    --no-build) build=0 ;;
    --no-deb) deb=0 ;;
    *) echo "package.sh: unknown argument '$arg' (expected --no-build, --no-deb)" >&2; exit 2 ;;
    esac
done

target=${CARGO_TARGET_DIR:-$PWD/target}
release="$target/release"

if [ "$build" -eq 1 ]; then
    echo "== cargo build --release (${PACKAGES[*]})" >&2
    cargo build --release --locked --bins "${PACKAGES[@]/#/--package=}" >&2
fi
for program in "${PROGRAMS[@]}"; do
    [ -x "$release/$program" ] || {
        echo "package.sh: $release/$program is missing: build it (drop --no-build)" >&2
        exit 1
    }
done

echo "== manual pages and completions -> $release/cli-docs" >&2
rm -rf "$release/cli-docs"
for program in "${PROGRAMS[@]}"; do
    "$release/$program" --write-cli-docs "$release/cli-docs"
done
# Debian compresses manual pages (-n: no time stamp, the same bytes every build).
gzip -9n "$release"/cli-docs/man/*.1

[ "$deb" -eq 1 ] || exit 0

if [ "$(cargo deb --version 2>/dev/null | awk '{print $2}')" != "$CARGO_DEB_VERSION" ]; then
    echo "== installing cargo-deb $CARGO_DEB_VERSION" >&2
    cargo install cargo-deb --locked --version "$CARGO_DEB_VERSION" >&2
fi
# dpkg-shlibdeps fills $auto (the libraries the binaries link); --strip drops the release
# profile's line tables (a fifth of the size).
for tool in dpkg-shlibdeps strip; do
    if ! command -v "$tool" >/dev/null 2>&1; then
        echo "== installing dpkg-dev and binutils (for $tool)" >&2
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -q >/dev/null
        apt-get install -y -q --no-install-recommends dpkg-dev binutils >/dev/null
    fi
done

echo "== cargo deb" >&2
# cargo deb prints the package's path as its last line.
deb_path=$(cargo deb --no-build --locked --strip -p daemon | tail -n 1)
[ -f "$deb_path" ] || { echo "package.sh: cargo deb made no package ($deb_path)" >&2; exit 1; }
echo "$deb_path"
