//! Reading a telemetry CSV back: the header's columns by name, each cell parsed on demand, and the
//! strict cell rule (empty or the telemetry's spelling of a non-finite value is absent).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::PlotError;

/// A telemetry CSV read back: the time column and every other column by name, cells parsed on demand.
#[derive(Debug, Clone)]
pub struct TelemetryTable {
    path: PathBuf,
    /// Column name → index, from the header.
    index: BTreeMap<String, usize>,
    /// The data lines' cells (raw text), with their 1-based line numbers.
    rows: Vec<(usize, Vec<String>)>,
    time: Vec<f64>,
}

impl TelemetryTable {
    /// Reads and checks the CSV at `path`.
    pub fn read(path: &Path) -> Result<TelemetryTable, PlotError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        TelemetryTable::parse(&text, path)
    }

    /// Parses CSV `text` (`name` is used in error messages). The header must name `time_s`, with no
    /// duplicate names; every data line must have as many cells as the header; `time_s` must be a finite
    /// number on every line and never decrease.
    pub fn parse(text: &str, name: &Path) -> Result<TelemetryTable, PlotError> {
        let err = |line: usize, message: String| PlotError::Csv {
            path: name.to_path_buf(),
            line,
            message,
        };
        // Every line is a record (`flexible`): a row of the wrong width is reported here, by line.
        let mut reader = ::csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(::csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut records = reader.records().map(|r| {
            r.map(|rec| {
                let line = rec.position().map_or(0, |p| p.line() as usize);
                (line, rec)
            })
            .map_err(|e| {
                let line = e.position().map_or(0, |p| p.line() as usize);
                err(line, format!("not CSV: {e}"))
            })
        });
        let header = match records.next().transpose()? {
            Some((_, h)) if !(h.len() == 1 && h[0].is_empty()) => h,
            _ => return Err(err(1, "empty file: no header row".into())),
        };
        let mut index = BTreeMap::new();
        for (i, col) in header.iter().enumerate() {
            if col.is_empty() {
                return Err(err(1, format!("header cell {} is empty", i + 1)));
            }
            if index.insert(col.to_string(), i).is_some() {
                return Err(err(
                    1,
                    format!("column `{col}` appears twice in the header"),
                ));
            }
        }
        let width = index.len();
        let Some(&time_col) = index.get("time_s") else {
            return Err(err(1, "the header has no `time_s` column".into()));
        };
        let mut rows = Vec::new();
        let mut time = Vec::new();
        for record in records {
            let (n, record) = record?;
            let cells: Vec<String> = record.iter().map(str::to_string).collect();
            if cells.len() != width {
                return Err(err(
                    n,
                    format!("{} cells, the header has {width}", cells.len()),
                ));
            }
            let cell = &cells[time_col];
            let t = match cell.parse::<f64>() {
                Ok(t) if !t.is_finite() => Err(NotANumber(cell.to_string())),
                _ => parse_number(cell),
            }
            .map_err(|m| err(n, format!("column `time_s`: {m}")))?;
            let Some(t) = t else {
                return Err(err(
                    n,
                    "column `time_s`: empty (every row needs a time)".into(),
                ));
            };
            if let Some(&prev) = time.last()
                && t < prev
            {
                return Err(err(
                    n,
                    format!("column `time_s`: {t} is earlier than the previous row's {prev}"),
                ));
            }
            time.push(t);
            rows.push((n, cells));
        }
        if rows.is_empty() {
            return Err(err(2, "no data rows after the header".into()));
        }
        Ok(TelemetryTable {
            path: name.to_path_buf(),
            index,
            rows,
            time,
        })
    }

    /// Number of data rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there are no data rows (never true for a parsed table).
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The `time_s` column, s.
    pub fn time(&self) -> &[f64] {
        &self.time
    }

    /// Whether the header names `name`.
    pub fn has(&self, name: &str) -> bool {
        self.index.contains_key(name)
    }

    /// Column `name` parsed as numbers, `None` for an empty cell or a non-finite value (`NaN`, `inf`,
    /// `-inf`); `Ok(None)` when the header lacks it. Any other cell that is not a finite number is an
    /// error naming its line and column.
    pub fn column(&self, name: &str) -> Result<Option<Vec<Option<f64>>>, PlotError> {
        let Some(&col) = self.index.get(name) else {
            return Ok(None);
        };
        self.rows
            .iter()
            .map(|(n, cells)| {
                parse_number(&cells[col]).map_err(|m| PlotError::Csv {
                    path: self.path.clone(),
                    line: *n,
                    message: format!("column `{name}`: {m}"),
                })
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }

    /// Column `name`, all `None` when the header lacks it.
    pub(super) fn column_or_empty(&self, name: &str) -> Result<Vec<Option<f64>>, PlotError> {
        Ok(self
            .column(name)?
            .unwrap_or_else(|| vec![None; self.rows.len()]))
    }
}

/// A telemetry cell that is neither empty, a finite number, nor one of the telemetry's spellings of
/// a non-finite value: the cell as written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{0}` is not a finite number")]
struct NotANumber(String);

/// An empty cell is `None`, and so is a non-finite value as the telemetry writes it (`NaN`, `inf`,
/// `-inf`: a fault, not drawn); anything else must be a finite number.
fn parse_number(cell: &str) -> Result<Option<f64>, NotANumber> {
    if cell.is_empty() || matches!(cell, "NaN" | "inf" | "-inf") {
        return Ok(None);
    }
    match cell.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(Some(v)),
        _ => Err(NotANumber(cell.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_parse_strictly() {
        assert_eq!(parse_number(""), Ok(None));
        assert_eq!(parse_number("-0.25"), Ok(Some(-0.25)));
        // The telemetry's own spellings of a non-finite value are gaps; no other spelling is accepted.
        assert_eq!(parse_number("NaN"), Ok(None));
        assert_eq!(parse_number("inf"), Ok(None));
        assert_eq!(parse_number("-inf"), Ok(None));
        assert_eq!(
            parse_number("nan").unwrap_err().to_string(),
            "`nan` is not a finite number"
        );
        assert!(parse_number("infinity").is_err());
        assert!(parse_number("+inf").is_err());
        assert!(parse_number("1.2.3").is_err());
    }
}
