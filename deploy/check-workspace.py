#!/usr/bin/env python3
"""Checks the workspace's manifests and sources against docs/architecture.md:

- a dependency named by two or more crates is declared once, in [workspace.dependencies], and
  every crate uses it with `workspace = true`;
- every crate takes edition, license, rust-version and version from the workspace;
- no source file outside tests is over 600 lines.

Prints each violation with its file and exits 1 if there is any.
"""
import pathlib
import sys
import tomllib

ROOT = pathlib.Path(__file__).resolve().parent.parent
MAX_LINES = 600


def main() -> int:
    root = tomllib.loads((ROOT / "Cargo.toml").read_text())
    members = root["workspace"]["members"]
    shared = root["workspace"].get("dependencies", {})
    problems = []
    users = {}
    for member in members:
        path = ROOT / member / "Cargo.toml"
        manifest = tomllib.loads(path.read_text())
        package = manifest["package"]
        for key in ("edition", "license", "rust-version", "version"):
            if package.get(key) != {"workspace": True}:
                problems.append(f"{path}: package.{key} must be `{key}.workspace = true`")
        for table in ("dependencies", "dev-dependencies", "build-dependencies"):
            for name, spec in manifest.get(table, {}).items():
                users.setdefault(name, []).append((path, table, spec))
    for name, uses in sorted(users.items()):
        crates = {path for path, _, _ in uses}
        if len(crates) < 2:
            continue
        if name not in shared:
            problems.append(
                f"{name} is used by {len(crates)} crates but not declared in [workspace.dependencies]"
            )
        for path, table, spec in uses:
            if not (isinstance(spec, dict) and spec.get("workspace") is True):
                problems.append(f"{path}: [{table}] {name} must be `{name}.workspace = true`")
    for source in sorted(ROOT.glob("**/src/**/*.rs")):
        rel = source.relative_to(ROOT)
        if rel.parts[0] == "target" or source.name == "tests.rs" or "tests" in source.parent.parts[-1:]:
            continue
        lines = len(source.read_text().splitlines())
        if lines > MAX_LINES:
            problems.append(f"{rel}: {lines} lines (at most {MAX_LINES} outside tests)")
    for problem in problems:
        print(f"workspace: {problem}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
