//! Reading the bench's CSV files: a header line naming the columns, then numbers. Errors name
//! the file and the line.

use std::path::{Path, PathBuf};

/// Why a bench file was refused.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// The file could not be read.
    #[error("{file}: cannot read")]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Anything wrong with the content, at a line.
    #[error("{file}:{line}: {reason}")]
    Content {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

/// A numeric table with named columns, each row remembering its line number.
#[derive(Debug, Clone)]
pub struct Table {
    file: PathBuf,
    /// Rows of the requested columns, in the requested order, with their line number.
    pub rows: Vec<(usize, Vec<f64>)>,
}

impl Table {
    /// Reads `path`, keeping `columns` (in that order) from a header that may hold others.
    pub fn read(path: &Path, columns: &[&str]) -> Result<Table, TableError> {
        let text = std::fs::read_to_string(path).map_err(|source| TableError::Io {
            file: path.to_owned(),
            source,
        })?;
        Table::parse(&text, path, columns)
    }

    /// Parses CSV text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path, columns: &[&str]) -> Result<Table, TableError> {
        let err = |line: usize, reason: String| TableError::Content {
            file: file.to_owned(),
            line,
            reason,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let (header_line, header) = lines.next().ok_or_else(|| {
            err(
                1,
                format!("empty file: expected a header `{}`", columns.join(",")),
            )
        })?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let index: Vec<usize> = columns
            .iter()
            .map(|c| {
                names.iter().position(|n| n == c).ok_or_else(|| {
                    err(
                        header_line,
                        format!("missing column `{c}` (header has: {})", names.join(", ")),
                    )
                })
            })
            .collect::<Result<_, _>>()?;
        let mut rows = Vec::new();
        for (line, text) in lines {
            let cells: Vec<&str> = text.split(',').map(str::trim).collect();
            if cells.len() != names.len() {
                return Err(err(
                    line,
                    format!("{} fields, the header has {}", cells.len(), names.len()),
                ));
            }
            let values = index
                .iter()
                .zip(columns)
                .map(|(&i, c)| {
                    cells[i]
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| err(line, format!("`{c}` is not a number: `{}`", cells[i])))
                })
                .collect::<Result<_, _>>()?;
            rows.push((line, values));
        }
        Ok(Table {
            file: file.to_owned(),
            rows,
        })
    }

    /// An error about this table at `line`.
    pub fn error(&self, line: usize, reason: impl Into<String>) -> TableError {
        TableError::Content {
            file: self.file.clone(),
            line,
            reason: reason.into(),
        }
    }

    /// Line of the last row (or 1), for errors about the whole table.
    pub fn last_line(&self) -> usize {
        self.rows.last().map_or(1, |r| r.0)
    }

    /// Refuses the table unless column `col` strictly increases, naming the first offending line.
    pub fn require_increasing(&self, col: usize, name: &str) -> Result<(), TableError> {
        for pair in self.rows.windows(2) {
            if pair[1].1[col] <= pair[0].1[col] {
                return Err(self.error(
                    pair[1].0,
                    format!(
                        "`{name}` must increase: {} after {}",
                        pair[1].1[col], pair[0].1[col]
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_are_found_by_name_and_errors_name_the_line() {
        let text = "# bench run 3\npwm_us,rpm,thrust_g\n1100,2300,60\n1200,3000,110\n";
        let t = Table::parse(text, Path::new("s.csv"), &["thrust_g", "pwm_us"]).unwrap();
        assert_eq!(
            t.rows,
            vec![(3, vec![60.0, 1100.0]), (4, vec![110.0, 1200.0])]
        );

        let e = Table::parse(text, Path::new("s.csv"), &["torque_nmm"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "s.csv:2: missing column `torque_nmm` (header has: pwm_us, rpm, thrust_g)"
        );
        let bad = "pwm_us,rpm\n1100,2300\n1200,lots\n";
        let e = Table::parse(bad, Path::new("s.csv"), &["rpm"]).unwrap_err();
        assert_eq!(e.to_string(), "s.csv:3: `rpm` is not a number: `lots`");
        let short = "pwm_us,rpm\n1100\n";
        assert!(
            Table::parse(short, Path::new("s.csv"), &["rpm"])
                .unwrap_err()
                .to_string()
                .starts_with("s.csv:2: 1 fields")
        );
    }

    #[test]
    fn non_monotonic_time_is_refused_at_its_line() {
        let text = "t_s,pwm_us,rpm\n0.0,1100,2000\n0.1,1100,2000\n0.05,1100,2000\n";
        let t = Table::parse(text, Path::new("step.csv"), &["t_s"]).unwrap();
        let e = t.require_increasing(0, "t_s").unwrap_err();
        assert_eq!(
            e.to_string(),
            "step.csv:4: `t_s` must increase: 0.05 after 0.1"
        );
    }
}
