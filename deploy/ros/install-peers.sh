#!/usr/bin/env bash
# Installs what the third-party ROS 2 peers of the end-to-end tests need (ros/peers/README.md),
# where it is missing: pip, then pinned versions of
#   cyclonedds     Eclipse Cyclone DDS for Python (its wheel ships libddsc)  ros/peers/dds_peer.py
#   rosbags        the ROS 2 message definitions the peer's types are made from
#   eclipse-zenoh  Zenoh for Python                                          (the Zenoh peer)
# Idempotent: a package already importable at its pinned version is left alone. Prints what it
# installed. Uses the python3 on PATH (or $PYTHON), like deploy/test.sh does for cantools.
set -euo pipefail

PY=${PYTHON:-python3}
# pip name, version, module to import
PINS=(
    "cyclonedds 11.0.1 cyclonedds"
    "rosbags 0.11.9 rosbags.typesys"
    "eclipse-zenoh 1.10.2 zenoh"
)

if ! command -v "$PY" >/dev/null 2>&1; then
    echo "install-peers: $PY not found" >&2
    exit 1
fi

if ! "$PY" -m pip --version >/dev/null 2>&1; then
    echo "== installing python3-pip (for the ROS 2 test peers)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends python3-pip >/dev/null
fi

# The pins whose module does not import, or whose installed version is another one.
missing=()
for pin in "${PINS[@]}"; do
    read -r name version module <<<"$pin"
    if ! "$PY" - "$name" "$version" "$module" >/dev/null 2>&1 <<'EOF'
import importlib, importlib.metadata, sys
name, version, module = sys.argv[1:]
importlib.import_module(module)
sys.exit(0 if importlib.metadata.version(name) == version else 1)
EOF
    then
        missing+=("$name==$version")
    fi
done

if [ ${#missing[@]} -eq 0 ]; then
    echo "install-peers: nothing to install (cyclonedds, rosbags, eclipse-zenoh at their pins)"
    exit 0
fi

echo "== installing ${missing[*]} (for the ROS 2 test peers)"
pip_install() {
    PIP_ROOT_USER_ACTION=ignore "$PY" -m pip install --quiet --disable-pip-version-check "$@"
}
if ! out=$(pip_install "${missing[@]}" 2>&1); then
    if grep -q externally-managed-environment <<<"$out"; then
        # A distribution's own python3 (PEP 668): install beside its packages, as root does here.
        echo "   (externally managed python: retrying with --break-system-packages)"
        pip_install --break-system-packages "${missing[@]}"
    else
        echo "$out" >&2
        exit 1
    fi
fi

for pin in "${PINS[@]}"; do
    read -r name version module <<<"$pin"
    if ! "$PY" -c "import $module" 2>/dev/null; then
        echo "install-peers: $name installed but 'import $module' fails" >&2
        exit 1
    fi
done
echo "install-peers: installed ${missing[*]}"
