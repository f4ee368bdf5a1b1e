//! The files a configuration was read from, kept as read: the daemon publishes them at start,
//! a recording stores them, and a replay loads the configuration from them instead of the disk,
//! so that it runs the controller the robot ran. [`Sources::sha256`] names the whole set.

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::ConfigError;

/// One file as it was read.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceFile {
    /// The path as the configuration named it (the main file as given, the others resolved
    /// against its folder).
    pub path: PathBuf,
    pub text: String,
}

/// Every file of one configuration, in the order they were read (the main file first).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Sources {
    pub files: Vec<SourceFile>,
}

impl Sources {
    /// The main configuration file's path (the first one read); empty before any read.
    pub fn main(&self) -> &Path {
        self.files
            .first()
            .map_or(Path::new(""), |f| f.path.as_path())
    }

    /// The recorded text of `path`, as [`crate::read()`] would have returned it.
    pub fn read(&self, path: &Path) -> Result<String, ConfigError> {
        self.files
            .iter()
            .find(|f| f.path == path)
            .map(|f| f.text.clone())
            .ok_or_else(|| ConfigError::NotRecorded {
                path: path.to_path_buf(),
            })
    }

    /// SHA-256 over every file, hex: for each file in order its path (UTF-8, lossy), a NUL, the
    /// length of its text as 8 little-endian bytes, the text. Two configurations with the same
    /// hash load the same controller.
    pub fn sha256(&self) -> String {
        let mut hash = Sha256::new();
        for f in &self.files {
            hash.update(f.path.to_string_lossy().as_bytes());
            hash.update([0]);
            hash.update((f.text.len() as u64).to_le_bytes());
            hash.update(f.text.as_bytes());
        }
        hash.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// As a TOML document, the form it travels and is stored in: `sha256` (of
    /// [`Sources::sha256`]) and `[[files]]` with `path` and `text`.
    pub fn to_toml(&self) -> String {
        let document = Document {
            sha256: self.sha256(),
            files: self.files.clone(),
        };
        // Paths and strings always serialise.
        toml::to_string(&document).unwrap_or_default()
    }

    /// Reads back what [`Sources::to_toml`] wrote and checks that the files still have the hash
    /// written with them; `origin` names where it came from in the error.
    pub fn from_toml(origin: &Path, text: &str) -> Result<Self, ConfigError> {
        let document: Document = crate::parse_toml(origin, text)?;
        let sources = Sources {
            files: document.files,
        };
        let actual = sources.sha256();
        if actual != document.sha256 {
            return Err(ConfigError::Parse {
                path: origin.to_path_buf(),
                message: format!(
                    "the files' sha256 is {actual}, not the {} recorded with them: the \
                     configuration was altered or damaged",
                    document.sha256
                ),
            });
        }
        Ok(sources)
    }
}

/// The serialised form of [`Sources`].
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Document {
    sha256: String,
    files: Vec<SourceFile>,
}

/// A file reader that keeps what it read: [`crate::read()`] with a memory.
#[derive(Debug, Default)]
pub struct Recorder {
    sources: RefCell<Sources>,
}

impl Recorder {
    /// Reads `path` from the disk (bounded, as [`crate::read()`]) and keeps its text.
    pub fn read(&self, path: &Path) -> Result<String, ConfigError> {
        let text = crate::read(path)?;
        self.sources.borrow_mut().files.push(SourceFile {
            path: path.to_path_buf(),
            text: text.clone(),
        });
        Ok(text)
    }

    pub fn into_sources(self) -> Sources {
        self.sources.into_inner()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_files() -> Sources {
        Sources {
            files: vec![
                SourceFile {
                    path: "cfg/balanced.toml".into(),
                    text: "rate_hz = 1000.0\n# a \"quoted\" comment\n".into(),
                },
                SourceFile {
                    path: "cfg/robot.toml".into(),
                    text: "[robot]\nm = 1.5\n\ttab = '''x'''\n".into(),
                },
            ],
        }
    }

    #[test]
    fn the_toml_form_reads_back_the_same_texts() {
        let s = two_files();
        let back = Sources::from_toml(Path::new("log"), &s.to_toml()).expect("reads back");
        assert_eq!(back, s);
        assert_eq!(back.sha256(), s.sha256());
        assert_eq!(back.main(), Path::new("cfg/balanced.toml"));
    }

    #[test]
    fn the_hash_changes_with_any_byte_or_name() {
        let s = two_files();
        let h = s.sha256();
        assert_eq!(h.len(), 64);
        let mut text = s.clone();
        text.files[1].text = text.files[1].text.replace("1.5", "1.6");
        assert_ne!(text.sha256(), h);
        let mut name = s.clone();
        name.files[1].path = "cfg/robot2.toml".into();
        assert_ne!(name.sha256(), h);
        // Moving a byte from one file to the next is a different configuration.
        let mut moved = s.clone();
        let c = moved.files[0].text.pop().expect("a byte");
        moved.files[1].text.insert(0, c);
        assert_ne!(moved.sha256(), h);
    }

    #[test]
    fn an_altered_file_is_refused_on_reading_back() {
        let text = two_files().to_toml().replace("m = 1.5", "m = 2.5");
        let e = Sources::from_toml(Path::new("log.mcap"), &text).expect_err("altered");
        assert!(e.to_string().contains("altered or damaged"), "{e}");
        assert!(e.to_string().contains("log.mcap"), "{e}");
    }

    #[test]
    fn a_file_not_recorded_is_named() {
        let e = two_files()
            .read(Path::new("cfg/profile.csv"))
            .expect_err("not recorded");
        assert!(e.to_string().contains("cfg/profile.csv"), "{e}");
    }
}
