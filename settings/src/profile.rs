//! A velocity profile file: CSV with the header `t,v,omega` (s, m/s, rad/s), read into the
//! controller's [`VelocityTable`].

use control::reference::TableError;
use control::VelocityTable;
use serde::Deserialize;
use thiserror::Error;

/// Why a velocity profile was refused.
#[derive(Debug, Error, PartialEq)]
pub enum ProfileError {
    #[error("velocity profile line {line}: {reason}")]
    Row { line: u64, reason: String },
    #[error("velocity profile has no rows")]
    Empty,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileRow {
    t: f64,
    v: f64,
    omega: f64,
}

/// Parses a profile; times start at 0 and increase. The first fault in the file's order is
/// reported, with its line (the header is line 1).
pub fn parse_profile(text: &str) -> Result<VelocityTable, ProfileError> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut unreadable = None;
    // The table takes the rows as they are read and stops at the first it refuses; a row that
    // cannot be read ends the rows there.
    let rows = reader
        .deserialize::<ProfileRow>()
        .map_while(|row| match row {
            Ok(row) => Some((row.t, row.v, row.omega)),
            Err(e) => {
                unreadable = Some(ProfileError::Row {
                    line: e.position().map_or(0, |p| p.line()),
                    reason: e.to_string(),
                });
                None
            }
        });
    let table = VelocityTable::from_points(rows);
    if let Some(e) = unreadable {
        return Err(e);
    }
    table.map_err(|e| match e {
        TableError::Point { index, fault } => ProfileError::Row {
            line: index as u64 + 2,
            reason: fault.to_string(),
        },
        TableError::Empty => ProfileError::Empty,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_csv_profile_keeps_its_rows() {
        let table = parse_profile("t,v,omega\n0,0,0\n2,0.4,0.2\n4, 0.4 ,0\n").unwrap();
        let rows: Vec<_> = table.rows().collect();
        assert_eq!(rows, [(0.0, 0.0, 0.0), (2.0, 0.4, 0.2), (4.0, 0.4, 0.0)]);
    }

    #[test]
    fn bad_profiles_name_the_line() {
        let cases = [
            (
                "t,v,omega\n0,0,0\n1,0.1,nan\n",
                "line 3",
                "omega is not finite",
            ),
            (
                "t,v,omega\n0,0,0\n1,0.1,0\n1,0.2,0\n",
                "line 4",
                "t must increase",
            ),
            ("t,v,omega\n0.5,0,0\n", "line 2", "first t must be 0"),
            ("t,v,omega\n0,0\n", "line 2", ""),
            ("t,v,w\n0,0,0\n", "line", "omega"),
            ("t,v,omega\n0,fast,0\n", "line 2", ""),
        ];
        for (text, line, reason) in cases {
            let msg = parse_profile(text).unwrap_err().to_string();
            assert!(
                msg.contains(line) && msg.contains(reason),
                "{text:?}: {msg}"
            );
        }
        assert_eq!(parse_profile("t,v,omega\n"), Err(ProfileError::Empty));
    }
}
