//! The one table `balanced commission` prints: a row per check with what was measured, what
//! was expected, the verdict and, for a failure, the configuration line to change.

use core::fmt;

/// A check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Pass,
    Fail,
    /// The check did not run (interrupted, or what it needs was missing): never a pass.
    NotChecked,
}

impl Verdict {
    /// As the table prints it.
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "FAIL",
            Verdict::NotChecked => "NOT CHECKED",
        }
    }
}

/// One check.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub check: String,
    pub measured: String,
    pub expected: String,
    pub verdict: Verdict,
    /// For a failure (or a check that did not run): the configuration line to change, or what
    /// to do; empty for a pass.
    pub change: String,
}

impl Row {
    pub fn pass(check: impl Into<String>, measured: String, expected: String) -> Self {
        Self {
            check: check.into(),
            measured,
            expected,
            verdict: Verdict::Pass,
            change: String::new(),
        }
    }

    pub fn fail(
        check: impl Into<String>,
        measured: String,
        expected: String,
        change: impl Into<String>,
    ) -> Self {
        Self {
            check: check.into(),
            measured,
            expected,
            verdict: Verdict::Fail,
            change: change.into(),
        }
    }

    pub fn not_checked(check: impl Into<String>, expected: String, why: impl Into<String>) -> Self {
        Self {
            check: check.into(),
            measured: "—".into(),
            expected,
            verdict: Verdict::NotChecked,
            change: why.into(),
        }
    }

    /// Pass when `ok`, otherwise a failure with `change`.
    pub fn judged(
        check: impl Into<String>,
        ok: bool,
        measured: String,
        expected: String,
        change: impl Into<String>,
    ) -> Self {
        if ok {
            Self::pass(check, measured, expected)
        } else {
            Self::fail(check, measured, expected, change)
        }
    }
}

/// Every row, in the order the checks ran.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    pub rows: Vec<Row>,
}

impl Table {
    /// Whether every check ran and passed.
    pub fn all_pass(&self) -> bool {
        !self.rows.is_empty() && self.rows.iter().all(|r| r.verdict == Verdict::Pass)
    }

    /// The rows that did not pass.
    pub fn failures(&self) -> impl Iterator<Item = &Row> {
        self.rows.iter().filter(|r| r.verdict != Verdict::Pass)
    }
}

const HEADER: [&str; 5] = ["check", "measured", "expected", "result", "change"];

fn cells(r: &Row) -> [&str; 5] {
    [
        &r.check,
        &r.measured,
        &r.expected,
        r.verdict.word(),
        &r.change,
    ]
}

impl fmt::Display for Table {
    /// Columns separated by " | ", padded to their widths (counted in characters: the table
    /// has ± and ≤ in it); a summary line under it.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut widths = HEADER.map(|h| h.chars().count());
        for r in &self.rows {
            for (w, c) in widths.iter_mut().zip(cells(r)) {
                *w = (*w).max(c.chars().count());
            }
        }
        let line = |f: &mut fmt::Formatter<'_>, cols: [&str; 5]| -> fmt::Result {
            let mut text = String::new();
            for (i, (c, w)) in cols.iter().zip(widths).enumerate() {
                if i > 0 {
                    text.push_str(" | ");
                }
                text.push_str(c);
                if i + 1 < cols.len() {
                    text.extend(std::iter::repeat_n(' ', w - c.chars().count()));
                }
            }
            writeln!(f, "{}", text.trim_end())
        };
        line(f, HEADER)?;
        let rule: Vec<String> = widths.iter().map(|w| "-".repeat(*w)).collect();
        writeln!(f, "{}", rule.join("-|-"))?;
        for r in &self.rows {
            line(f, cells(r))?;
        }
        let failed = self
            .rows
            .iter()
            .filter(|r| r.verdict == Verdict::Fail)
            .count();
        let unchecked = self
            .rows
            .iter()
            .filter(|r| r.verdict == Verdict::NotChecked)
            .count();
        writeln!(
            f,
            "{} checks: {} pass, {failed} FAIL, {unchecked} not checked",
            self.rows.len(),
            self.rows.len() - failed - unchecked
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_line_up_and_the_summary_counts() {
        let t = Table {
            rows: vec![
                Row::pass("a", "1 ± 2".into(), "≤ 3".into()),
                Row::fail("longer check", "x".into(), "y".into(), "k = 1"),
                Row::not_checked("c", "z".into(), "interrupted"),
            ],
        };
        let text = t.to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 6, "{text}");
        // Every row's second column starts at the same character.
        let col = |l: &str| l.chars().position(|c| c == '|').unwrap();
        assert!(lines[..5].iter().all(|l| col(l) == col(lines[0])), "{text}");
        assert!(lines[3].contains("FAIL") && lines[3].ends_with("k = 1"));
        assert_eq!(lines[5], "3 checks: 1 pass, 1 FAIL, 1 not checked");
        assert!(!t.all_pass());
        assert!(!Table::default().all_pass());
    }
}
