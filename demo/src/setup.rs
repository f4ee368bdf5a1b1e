//! What the demo's processes are started with: the paper's two cases, the configuration files
//! written for one run, and where the other binaries are.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

/// The paper's two cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DemoCase {
    Line,
    Circle,
}

/// The `[reference]` lines of deploy/config/paper.toml, which runs the circle.
pub const CIRCLE: &str =
    "kind = \"circle\"\nv = 0.2\nomega = 0.1\nstart = [0.5, -0.2, 1.0471975511965976]";

impl DemoCase {
    /// The case's name, also the simulator's scenario.
    pub fn name(self) -> &'static str {
        match self {
            DemoCase::Line => "line",
            DemoCase::Circle => "circle",
        }
    }

    /// The `[reference]` lines of the daemon's configuration for this case.
    pub fn reference(self) -> &'static str {
        match self {
            DemoCase::Line => "kind = \"line\"\nv = 0.2\nomega = 0.0\nstart = [0.28, 0.52, 0.0]",
            DemoCase::Circle => CIRCLE,
        }
    }
}

/// deploy/config of the source tree this binary was built in, or of the working directory.
pub fn find_config_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let candidates = [
        PathBuf::from("deploy/config"),
        // target/<profile>/balanced-demo → <repo>/deploy/config
        exe.parent()
            .and_then(Path::parent)
            .and_then(Path::parent)
            .map(|p| p.join("deploy/config"))
            .unwrap_or_default(),
        PathBuf::from("/usr/local/share/balanced/config"),
    ];
    candidates
        .into_iter()
        .find(|d| d.join("paper.toml").is_file() && d.join("sim.toml").is_file())
        .context("cannot find deploy/config (paper.toml, sim.toml): run from the source tree or pass --config-dir")
}

/// Another binary of the system, installed or built next to this one.
pub fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let path = exe.with_file_name(name);
    if !path.is_file() {
        bail!(
            "{} not found next to {} (build the workspace: cargo build --release)",
            name,
            exe.display()
        );
    }
    Ok(path)
}

/// A copy of `file` from `from` into `to` with substitutions, each of which must apply.
pub fn write_config(from: &Path, to: &Path, file: &str, subs: &[(&str, &str)]) -> Result<PathBuf> {
    let mut text =
        std::fs::read_to_string(from.join(file)).with_context(|| format!("reading {file}"))?;
    for (a, b) in subs {
        if !text.contains(a) {
            bail!("{file} has no {a:?} to replace");
        }
        text = text.replace(a, b);
    }
    let path = to.join(file);
    std::fs::write(&path, text)?;
    Ok(path)
}

/// A path as a command-line argument.
pub fn path_str(p: &Path) -> Result<&str> {
    p.to_str()
        .with_context(|| format!("{} is not UTF-8", p.display()))
}
