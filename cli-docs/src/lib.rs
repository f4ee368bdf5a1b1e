//! The manual pages and shell completions of every balanced program, generated from the same
//! clap definition that parses its command line, so they cannot drift from it.
//!
//! Each program parses with [`parse`] instead of `Cli::parse()`. Started as
//! `PROGRAM --write-cli-docs DIR` (that exact first argument, never listed in `--help`), it
//! writes into `DIR` and exits instead of running:
//!
//! - `man/PROGRAM.1` and one `man/PROGRAM-SUBCOMMAND.1` per subcommand (clap_mangen);
//! - `bash/PROGRAM`, `zsh/_PROGRAM`, `fish/PROGRAM.fish` (clap_complete), named as the
//!   shells look them up in their vendor directories.
//!
//! `deploy/package.sh` runs every built program this way and installs the result.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use clap::Parser;
use clap_complete::Shell;

/// The first argument that asks for the documents instead of a run.
pub const WRITE_FLAG: &str = "--write-cli-docs";

/// A document that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{WRITE_FLAG} takes exactly one argument, the output directory")]
    Usage,
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// `C::parse()`, unless the first argument is [`WRITE_FLAG`]: then the documents of `C` are
/// written and the process exits (0, or 1 naming what failed).
pub fn parse<C: Parser>() -> C {
    let args: Vec<OsString> = std::env::args_os().collect();
    if args.get(1).is_some_and(|a| a == WRITE_FLAG) {
        let written = match args.get(2).filter(|_| args.len() == 3) {
            Some(dir) => write(C::command(), Path::new(dir)),
            None => Err(Error::Usage),
        };
        if let Err(e) = written {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
        std::process::exit(0);
    }
    C::parse()
}

/// Writes the manual pages and the completions of `cmd` (named as installed) under `dir`.
pub fn write(cmd: clap::Command, dir: &Path) -> Result<(), Error> {
    let mut cmd = without_help_subcommand(cmd);
    let name = cmd.get_name().to_string();
    let man = dir.join("man");
    mkdir(&man)?;
    // Subcommands' pages name their parent (`balanced-monitor-command`), as git's do.
    cmd.build();
    clap_mangen::generate_to(cmd.clone(), &man).map_err(|source| Error::Io {
        path: man.clone(),
        source,
    })?;
    for (shell, file) in [
        (Shell::Bash, format!("bash/{name}")),
        (Shell::Zsh, format!("zsh/_{name}")),
        (Shell::Fish, format!("fish/{name}.fish")),
    ] {
        let path = dir.join(file);
        mkdir(path.parent().expect("a file in a directory"))?;
        let mut script = Vec::new();
        clap_complete::generate(shell, &mut cmd, &name, &mut script);
        std::fs::write(&path, script).map_err(|source| Error::Io { path, source })?;
    }
    Ok(())
}

/// clap's generated `help` subcommands would each get a page of their own that says nothing
/// (`PROGRAM-help-SUBCOMMAND.1`); `--help` stays.
fn without_help_subcommand(cmd: clap::Command) -> clap::Command {
    let names: Vec<String> = cmd
        .get_subcommands()
        .map(|sub| sub.get_name().to_string())
        .collect();
    let cmd = if names.is_empty() {
        cmd
    } else {
        cmd.disable_help_subcommand(true)
    };
    names.iter().fold(cmd, |cmd, name| {
        cmd.mut_subcommand(name, without_help_subcommand)
    })
}

fn mkdir(path: &Path) -> Result<(), Error> {
    std::fs::create_dir_all(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[derive(Parser)]
    #[command(name = "example", version, about = "An example")]
    struct Cli {
        #[command(subcommand)]
        command: Sub,
    }

    #[derive(clap::Subcommand)]
    enum Sub {
        /// Runs it.
        Run {
            #[arg(long)]
            config: String,
        },
    }

    #[test]
    fn writes_pages_for_the_program_and_its_subcommands_and_three_completions() {
        let dir = std::env::temp_dir().join(format!("cli-docs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        write(Cli::command(), &dir).unwrap();
        for file in [
            "man/example.1",
            "man/example-run.1",
            "bash/example",
            "zsh/_example",
            "fish/example.fish",
        ] {
            let text =
                std::fs::read_to_string(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
            assert!(text.contains("example"), "{file}");
        }
        assert!(!dir.join("man/example-help.1").exists());
        let page = std::fs::read_to_string(dir.join("man/example-run.1")).unwrap();
        assert!(page.contains("config"), "{page}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
