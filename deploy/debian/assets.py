#!/usr/bin/env python3
"""Prints the package's files, one `SOURCE<TAB>DEST<TAB>MODE` line each, from the one list of
them: [package.metadata.deb] assets in daemon/Cargo.toml, globs expanded as cargo deb expands
them (sources relative to daemon/, target/release/ in the build's target directory), less
the lintian overrides, which only the package has.

  assets.py TARGET_DIR
"""
import glob
import pathlib
import sys
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[2]
CRATE = ROOT / "daemon"


def main() -> int:
    if len(sys.argv) != 2:
        print("usage: assets.py TARGET_DIR", file=sys.stderr)
        return 2
    target = pathlib.Path(sys.argv[1])
    manifest = tomllib.loads((CRATE / "Cargo.toml").read_text())
    assets = manifest["package"]["metadata"]["deb"]["assets"]
    for source, dest, mode in assets:
        if dest.startswith("usr/share/lintian/"):
            continue  # the package's own, meaningless elsewhere
        if source.startswith("target/release/"):
            pattern = str(target / "release" / source.removeprefix("target/release/"))
        else:
            pattern = str((CRATE / source).resolve())
        matches = sorted(glob.glob(pattern))
        if not matches:
            print(f"assets.py: nothing at {pattern} (daemon/Cargo.toml, assets)", file=sys.stderr)
            return 1
        for path in matches:
            name = pathlib.Path(path).name
            to = dest + name if dest.endswith("/") else dest
            print(f"{path}\t/{to}\t{mode}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
