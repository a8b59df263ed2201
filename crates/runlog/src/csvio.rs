//! CSV with a prescribed header, read with line numbers and written in round-trip form.

use std::path::Path;

use crate::error::{Error, ErrorKind};
use crate::problem::quoted;

/// One data row with its location, for error messages that name file, line and field.
pub(crate) struct Row<'a> {
    pub path: &'a Path,
    pub line: u64,
    columns: &'a [&'a str],
    record: csv::StringRecord,
}

impl Row<'_> {
    fn field(&self, i: usize) -> &str {
        self.record.get(i).unwrap_or("")
    }

    fn column_name(&self, i: usize) -> &str {
        self.columns[i].trim_start_matches('#')
    }

    pub fn error(&self, kind: ErrorKind, message: impl Into<String>) -> Error {
        Error::new(kind, self.path, Some(self.line), message)
    }

    /// Field `i` parsed as a `T`, or an error saying it cannot be read as `what`.
    fn parsed<T: std::str::FromStr>(&self, i: usize, what: &str) -> Result<T, Error> {
        self.field(i).parse::<T>().map_err(|_| {
            let msg = format!(
                "field `{}`: cannot read {} as {what}",
                self.column_name(i),
                quoted(self.field(i))
            );
            self.error(ErrorKind::Parse, msg)
        })
    }

    /// An integer timestamp in nanoseconds.
    pub fn ns(&self, i: usize) -> Result<i64, Error> {
        self.parsed(i, "integer nanoseconds")
    }

    /// A finite float.
    pub fn f64(&self, i: usize) -> Result<f64, Error> {
        let value: f64 = self.parsed(i, "a number")?;
        if !value.is_finite() {
            let msg = format!(
                "field `{}` is {}; a finite value is required",
                self.column_name(i),
                match self.field(i).len() {
                    0..=60 => self.field(i).to_string(),
                    _ => quoted(self.field(i)),
                }
            );
            return Err(self.error(ErrorKind::NotFinite, msg));
        }
        Ok(value)
    }

    /// Three consecutive finite floats starting at column `i`.
    pub fn vec3(&self, i: usize) -> Result<nalgebra::Vector3<f64>, Error> {
        Ok(nalgebra::Vector3::new(
            self.f64(i)?,
            self.f64(i + 1)?,
            self.f64(i + 2)?,
        ))
    }

    /// A float that may be `NaN` (a value not computed), not infinite.
    pub fn f64_or_nan(&self, i: usize) -> Result<f64, Error> {
        match self.field(i) {
            "NaN" => Ok(f64::NAN),
            _ => self.f64(i),
        }
    }

    /// A count.
    pub fn count(&self, i: usize) -> Result<usize, Error> {
        self.parsed(i, "a count")
    }

    /// A flag written as 0 or 1.
    pub fn flag(&self, i: usize) -> Result<bool, Error> {
        match self.field(i) {
            "0" => Ok(false),
            "1" => Ok(true),
            other => {
                let msg = format!(
                    "field `{}`: {} is not 0 or 1",
                    self.column_name(i),
                    quoted(other)
                );
                Err(self.error(ErrorKind::Parse, msg))
            }
        }
    }

    /// A text field, which may be empty.
    pub fn any_text(&self, i: usize) -> String {
        self.field(i).to_string()
    }

    /// A non-empty text field.
    pub fn text(&self, i: usize) -> Result<String, Error> {
        let s = self.field(i);
        if s.is_empty() {
            let msg = format!("field `{}` is empty", self.column_name(i));
            return Err(self.error(ErrorKind::Parse, msg));
        }
        Ok(s.to_string())
    }
}

/// Read every data row of `path`, whose first line must be `columns` (compared field by field,
/// spaces around commas ignored), calling `on_row` for each. A last line with no line end was
/// most likely cut while the file was written (`-9.867` cut to `-9` still parses): it is not
/// read, and its line number is returned so the caller can report it.
fn read_rows(
    path: &Path,
    columns: &[&str],
    on_row: impl FnMut(Row<'_>) -> Result<(), Error>,
) -> Result<Option<u64>, Error> {
    let bytes = vanspr_files::read_regular(path).map_err(|e| Error::io(path, e))?;
    parse_rows(path, &bytes, columns, on_row)
}

/// Every data row of `path` (as [`read_rows`]) parsed by `parse`, refusing an unterminated
/// last line.
pub(crate) fn read_all<T>(
    path: &Path,
    columns: &[&str],
    mut parse: impl FnMut(&Row<'_>) -> Result<T, Error>,
) -> Result<Vec<T>, Error> {
    let mut rows = Vec::new();
    let unterminated = read_rows(path, columns, |row| {
        rows.push(parse(&row)?);
        Ok(())
    })?;
    refuse_unterminated(path, unterminated)?;
    Ok(rows)
}

/// [`read_rows`] on the bytes of `path`, already read.
pub(crate) fn parse_rows(
    path: &Path,
    bytes: &[u8],
    columns: &[&str],
    mut on_row: impl FnMut(Row<'_>) -> Result<(), Error>,
) -> Result<Option<u64>, Error> {
    let (complete, unterminated_line) = match bytes.iter().rposition(|b| *b == b'\n') {
        Some(last_end) if last_end + 1 < bytes.len() => {
            let tail = &bytes[last_end + 1..];
            let line = bytes.iter().filter(|b| **b == b'\n').count() as u64 + 1;
            let blank = tail.iter().all(u8::is_ascii_whitespace);
            (&bytes[..=last_end], (!blank).then_some(line))
        }
        _ => (bytes, None),
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(complete);
    let mut records = reader.records();
    let header = match records.next() {
        Some(record) => record.map_err(|e| csv_error(path, e))?,
        None => {
            return Err(Error::new(
                ErrorKind::Header,
                path,
                Some(1),
                format!("file is empty; expected the header `{}`", columns.join(",")),
            ))
        }
    };
    if header.iter().ne(columns.iter().copied()) {
        let got: Vec<&str> = header.iter().collect();
        let msg = format!(
            "wrong header: expected `{}`, got `{}`",
            columns.join(","),
            got.join(",")
        );
        return Err(Error::new(ErrorKind::Header, path, Some(1), msg));
    }
    for record in records {
        let record = record.map_err(|e| csv_error(path, e))?;
        let line = record.position().map_or(0, |p| p.line());
        if record.len() == 1 && record.get(0) == Some("") {
            continue;
        }
        if record.len() != columns.len() {
            let msg = format!("expected {} fields, got {}", columns.len(), record.len());
            return Err(Error::new(ErrorKind::Parse, path, Some(line), msg));
        }
        on_row(Row {
            path,
            line,
            columns,
            record,
        })?;
    }
    Ok(unterminated_line)
}

/// The problem an unterminated last line (from [`read_rows`]) is reported as.
pub(crate) fn unterminated_problem(path: &Path, line: u64) -> crate::Problem {
    crate::Problem::at(
        path,
        line,
        "the last line has no line end, so it may have been cut short while the file was written; it is not used",
    )
}

fn csv_error(path: &Path, err: csv::Error) -> Error {
    let line = err.position().map(|p| p.line());
    Error::new(ErrorKind::Parse, path, line, err.to_string())
}

/// For files this program wrote whole (solutions): a last line with no line end means the file
/// was cut, and what it holds is not the whole solution.
fn refuse_unterminated(path: &Path, unterminated: Option<u64>) -> Result<(), Error> {
    match unterminated {
        Some(line) => Err(Error::new(
            ErrorKind::Parse,
            path,
            Some(line),
            "the last line has no line end: the file is truncated",
        )),
        None => Ok(()),
    }
}

/// Format a float so that parsing it gives back the same bits.
pub(crate) fn f(value: f64) -> String {
    format!("{value:?}")
}

/// Write a CSV file (header plus rows) atomically.
pub(crate) fn write_csv(
    path: &Path,
    columns: &[&str],
    rows: impl Iterator<Item = String>,
) -> Result<(), Error> {
    let mut text = columns.join(",");
    text.push('\n');
    for row in rows {
        text.push_str(&row);
        text.push('\n');
    }
    crate::write_atomically(path, text.as_bytes())
}
