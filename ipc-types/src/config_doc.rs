//! The daemon's configuration as its clients read it from `{prefix}/config`: the TOML document
//! of the files the daemon loaded (`sha256`, then `[[files]]` with `path` and `text`, the main
//! configuration first, the others resolved against its folder). Clients take from it what they
//! must agree with the daemon on (velocity bounds, the robot's wheels) instead of a copy of
//! their own that could differ.

use std::path::Path;

/// The document, its files parsed.
#[derive(Debug, Clone)]
pub struct ConfigDocument {
    main: toml::Table,
    robot: Option<toml::Table>,
}

impl ConfigDocument {
    /// Parses the document; an error names what is missing or malformed.
    pub fn parse(document: &str) -> Result<Self, String> {
        let doc: toml::Table = toml::from_str(document).map_err(|e| e.to_string())?;
        let files = doc
            .get("files")
            .and_then(|f| f.as_array())
            .ok_or("no [[files]]")?;
        fn text_of(f: &toml::Value) -> Option<&str> {
            f.get("text").and_then(|t| t.as_str())
        }
        let main_file = files.first().ok_or("no [[files]] with a text")?;
        let main: toml::Table =
            toml::from_str(text_of(main_file).ok_or("no [[files]] with a text")?)
                .map_err(|e| format!("the main configuration: {e}"))?;
        // The robot's parameters: the file the main one names as `robot_params`.
        let robot = match (
            main.get("robot_params").and_then(|p| p.as_str()),
            main_file.get("path").and_then(|p| p.as_str()),
        ) {
            (Some(name), Some(main_path)) => {
                let want = Path::new(main_path)
                    .parent()
                    .unwrap_or(Path::new(""))
                    .join(name);
                match files.iter().find(|f| {
                    f.get("path").and_then(|p| p.as_str()).map(Path::new) == Some(want.as_path())
                }) {
                    Some(f) => Some(
                        toml::from_str(text_of(f).unwrap_or_default())
                            .map_err(|e| format!("{}: {e}", want.display()))?,
                    ),
                    None => None,
                }
            }
            _ => None,
        };
        Ok(Self { main, robot })
    }

    /// A positive finite number of the main configuration (`section.key`); `None` when it is
    /// not given (the daemon's default applies) or is not such a number.
    pub fn number(&self, section: &str, key: &str) -> Option<f64> {
        positive(self.main.get(section)?.get(key)?)
    }

    /// A positive finite number of the robot's parameters (`section.key` of `robot_params`).
    pub fn robot_number(&self, section: &str, key: &str) -> Option<f64> {
        positive(self.robot.as_ref()?.get(section)?.get(key)?)
    }
}

fn positive(v: &toml::Value) -> Option<f64> {
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .filter(|x| x.is_finite() && *x > 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = r#"sha256 = "00"

[[files]]
path = "/etc/balanced/balanced.toml"
text = """
robot_params = "robot.toml"
[reference]
max_speed_m_s = 0.5
max_yaw_rate_rad_s = 1
"""

[[files]]
path = "/etc/balanced/robot.toml"
text = """
[robot]
r = 0.065
d_bar = 0.36
"""
"#;

    #[test]
    fn numbers_of_the_main_file_and_of_the_robot_parameters() {
        let doc = ConfigDocument::parse(DOC).unwrap();
        assert_eq!(doc.number("reference", "max_speed_m_s"), Some(0.5));
        assert_eq!(doc.number("reference", "max_yaw_rate_rad_s"), Some(1.0));
        assert_eq!(doc.number("reference", "absent"), None);
        assert_eq!(doc.robot_number("robot", "r"), Some(0.065));
        assert_eq!(doc.robot_number("robot", "d_bar"), Some(0.36));
    }

    #[test]
    fn a_robot_file_that_was_not_recorded_gives_no_numbers() {
        let doc = ConfigDocument::parse(&DOC.replace("/etc/balanced/robot.toml", "/x/robot.toml"))
            .unwrap();
        assert_eq!(doc.robot_number("robot", "r"), None);
        assert_eq!(doc.number("reference", "max_speed_m_s"), Some(0.5));
    }

    #[test]
    fn malformed_documents_are_named() {
        assert!(ConfigDocument::parse("x = ").is_err());
        assert_eq!(
            ConfigDocument::parse("sha256 = \"0\"").unwrap_err(),
            "no [[files]]"
        );
        assert!(
            ConfigDocument::parse(&DOC.replace("max_speed_m_s = 0.5", "max_speed_m_s = ["))
                .unwrap_err()
                .starts_with("the main configuration")
        );
    }

    #[test]
    fn zero_negative_and_non_numbers_are_not_bounds() {
        for bad in ["0", "-1.0", "\"fast\"", "nan"] {
            let doc = ConfigDocument::parse(
                &DOC.replace("max_speed_m_s = 0.5", &format!("max_speed_m_s = {bad}")),
            )
            .unwrap();
            assert_eq!(doc.number("reference", "max_speed_m_s"), None, "{bad}");
        }
    }
}
