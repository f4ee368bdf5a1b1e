#!/usr/bin/env bash
# Installs the robot side from the source tree on a distribution without the Debian package
# (docs/install.md): the package's files (deploy/debian/assets.py, from daemon/Cargo.toml)
# under PREFIX, the units, sysusers, tmpfiles and udev rules in /etc (where local files go),
# their /usr/bin paths rewritten to PREFIX/bin, then the package's own postinst. Like the
# package it never enables, starts or restarts a service. Idempotent; edited files under
# /etc/balanced are kept.
#   deploy/install.sh [--prefix DIR] [--root DIR] [--no-build] [--dry-run] [--uninstall [--purge]]
# --root DIR installs into DIR as if it were / (for images and tests) and runs no maintainer
# script. --uninstall stops the services (the robot falls: on the stand), removes the files
# and keeps edited configurations unless --purge (which also runs the package's purge).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)

prefix=/usr/local root="" build=1 dry=0 uninstall=0 purge=0
while [ $# -gt 0 ]; do
    case "$1" in
    --prefix) prefix=${2:?--prefix takes a directory}; shift ;;
    --root) root=${2:?--root takes a directory}; shift ;;
    --no-build) build=0 ;;
    --dry-run) dry=1 ;;
    --uninstall) uninstall=1 ;;
    --purge) purge=1 ;;
    *) echo "install.sh: unknown argument '$1' (see the head of $0)" >&2; exit 2 ;;
    esac
    shift
done
[ "$purge" -eq 0 ] || [ "$uninstall" -eq 1 ] || { echo "install.sh: --purge goes with --uninstall" >&2; exit 2; }
case "$prefix" in /*) ;; *) echo "install.sh: --prefix must be absolute, not '$prefix'" >&2; exit 2 ;; esac
prefix=${prefix%/}
root=${root%/}

target=${CARGO_TARGET_DIR:-$repo/target}
if [ "$uninstall" -eq 0 ]; then
    # The binaries, and the manual pages and completions generated from them.
    flags=(--no-deb)
    [ "$build" -eq 1 ] || flags+=(--no-build)
    "$repo/deploy/package.sh" "${flags[@]}"
fi

# Where a file of the package goes in a source install.
place() {
    case "$1" in
    /usr/lib/systemd/system/*) echo "/etc/systemd/system/${1#/usr/lib/systemd/system/}" ;;
    /usr/lib/sysusers.d/*) echo "/etc/sysusers.d/${1#/usr/lib/sysusers.d/}" ;;
    /usr/lib/tmpfiles.d/*) echo "/etc/tmpfiles.d/${1#/usr/lib/tmpfiles.d/}" ;;
    /usr/lib/udev/rules.d/*) echo "/etc/udev/rules.d/${1#/usr/lib/udev/rules.d/}" ;;
    # vendor-completions is Debian's; zsh's own place outside the distribution's files.
    /usr/share/zsh/vendor-completions/*) echo "$prefix/share/zsh/site-functions/${1##*/}" ;;
    /usr/*) echo "$prefix/${1#/usr/}" ;;
    *) echo "$1" ;;
    esac
}
# The units and the sudoers drop-in name the package's paths; point them at PREFIX.
rewrites() {
    case "$1" in
    /usr/lib/systemd/system/* | /etc/sudoers.d/*) return 0 ;;
    *) return 1 ;;
    esac
}
content() { # SOURCE PACKAGED-PATH: the file as installed
    if rewrites "$2"; then
        sed -e "s#/usr/bin/#$prefix/bin/#g" -e "s#/usr/share/doc/#$prefix/share/doc/#g" "$1"
    else
        cat "$1"
    fi
}
run() {
    echo "+ $*"
    [ "$dry" -eq 1 ] || "$@"
}
maintainer_script() { # NAME ARG
    if [ -n "$root" ]; then
        echo "skipped: $1 $2 (--root: nothing runs on this system)"
    else
        run sh "$repo/deploy/debian/$1" "$2"
    fi
}

mapfile -t assets < <(python3 "$repo/deploy/debian/assets.py" "$target")
[ "${#assets[@]}" -gt 0 ] || { echo "install.sh: no files to install" >&2; exit 1; }

if [ "$uninstall" -eq 1 ]; then
    maintainer_script prerm remove
    for line in "${assets[@]}"; do
        IFS=$'\t' read -r source packaged mode <<<"$line"
        dest="$root$(place "$packaged")"
        [ -e "$dest" ] || continue
        if [ "$purge" -eq 0 ] && [[ $packaged == /etc/balanced/* ]] && ! content "$source" "$packaged" | cmp -s - "$dest"; then
            echo "kept (edited): $dest"
            continue
        fi
        run rm -f "$dest"
    done
    # The package's own directories (those named balanced and below them), once empty.
    dirs=()
    for line in "${assets[@]}"; do
        IFS=$'\t' read -r source packaged mode <<<"$line"
        dir=$(dirname "$root$(place "$packaged")")
        while [[ $dir == */balanced || $dir == */balanced/* ]]; do
            dirs+=("$dir")
            dir=$(dirname "$dir")
        done
    done
    while read -r dir; do
        [ -d "$dir" ] && [ -z "$(ls -A "$dir")" ] && run rmdir "$dir"
    done < <(printf '%s\n' "${dirs[@]}" | sort -u -r)
    maintainer_script postrm remove
    [ "$purge" -eq 0 ] || maintainer_script postrm purge
    exit 0
fi

for line in "${assets[@]}"; do
    IFS=$'\t' read -r source packaged mode <<<"$line"
    dest="$root$(place "$packaged")"
    if [ -e "$dest" ] && content "$source" "$packaged" | cmp -s - "$dest"; then
        continue
    fi
    if [ -e "$dest" ] && [[ $packaged == /etc/balanced/* ]]; then
        echo "kept (edited): $dest (the shipped one: $source)"
        continue
    fi
    echo "+ install -m $mode $source $dest"
    if [ "$dry" -eq 0 ]; then
        mkdir -p "$(dirname "$dest")"
        content "$source" "$packaged" >"$dest.balanced-new"
        chmod "$mode" "$dest.balanced-new"
        mv -f "$dest.balanced-new" "$dest"
    fi
done
maintainer_script postinst configure
echo "installed under $root$prefix; nothing was enabled or started (docs/install.md)"
