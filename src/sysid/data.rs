//! The dataset as CSV, the form an experiment is kept in and handed to the fit.
//!
//! ```text
//! # pitwall sysid data
//! # ts_s = 0.05
//! t,segment,role,px,py,phi,vx,vy,omega,d,delta
//! 0,launch-0.3,fit,0,0,0,0,0,0,0.3,0
//! ```
//!
//! Decisions:
//! - Lines starting with `#` are comments, blank lines are skipped; the header is the first
//!   other line. `# ts_s = <number>` gives the sample time; without it the reader takes the
//!   step between the first two consecutive rows of one segment.
//! - Columns may come in any order and extra columns (a recorder's true state, say) are
//!   ignored; the eleven of [`COLUMNS`] are required. Fields are not quoted.
//! - Segments are identified by name, numbered in order of first appearance; a name seen with
//!   two roles is an error.
//! - Time strictly increases. Within a segment consecutive rows are a whole number of sample
//!   times apart: a dropped sample only removes a one-step pair ([`Dataset::pairs`]), a step
//!   that is no multiple of `ts` is an error.
//! - Every problem is an error, never a skipped row: a NaN in a measurement is a broken
//!   recording, not a gap. Messages read `file:line:col: column: problem` (1-based, col in
//!   characters), the form editors turn into a link, as [`crate::scenario::ConfigError`].
//! - Numbers are written with Rust's `{}` for `f64`, the shortest text that reads back to the
//!   same bits, so a write → read round trip is exact.

use std::path::{Path, PathBuf};

use super::{Dataset, Role, Sample, Segment};
use crate::scenario::Location;

/// The required columns, in the order the writer puts them.
pub const COLUMNS: [&str; 11] =
    ["t", "segment", "role", "px", "py", "phi", "vx", "vy", "omega", "d", "delta"];

/// The comment key that carries the sample time.
const TS_KEY: &str = "ts_s";

/// Below this spread an input column counts as constant.
const CONSTANT_TOL: f64 = 1e-9;

/// The fit needs the car faster than this somewhere in the fit segments (m/s).
const MIN_VX: f64 = 0.5;

/// Why a dataset was refused. The `Display` text is complete on one line and always names
/// the file.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{}: cannot read the file: {error}", path.display())]
    Read { path: PathBuf, error: std::io::Error },
    /// A problem at a place: `file:line:col: column: problem`; `column` empty for a line.
    #[error("{at}: {}{message}", prefix(.column))]
    At { at: Location, column: String, message: String },
    /// A problem of the whole dataset: `file: column: problem`.
    #[error("{}: {}{message}", path.display(), prefix(.column))]
    Data { path: PathBuf, column: String, message: String },
}

fn prefix(column: &str) -> String {
    if column.is_empty() {
        String::new()
    } else {
        format!("{column}: ")
    }
}

impl DataError {
    /// Where in the file the error is, when it is at a place.
    pub fn location(&self) -> Option<&Location> {
        match self {
            DataError::At { at, .. } => Some(at),
            _ => None,
        }
    }
}

/// The dataset as CSV text in the format of the module doc.
pub fn write_csv(data: &Dataset) -> String {
    let mut out =
        format!("# pitwall sysid data\n# {TS_KEY} = {}\n{}\n", data.ts, COLUMNS.join(","));
    for s in &data.samples {
        let seg = data.segments.get(s.segment);
        let name = seg.map_or("", |g| g.name.as_str());
        let role = seg.map_or(Role::Fit, |g| g.role).name();
        let [px, py, phi, vx, vy, omega] = s.x;
        let [d, delta] = s.u;
        let t = s.t;
        out.push_str(&format!("{t},{name},{role},{px},{py},{phi},{vx},{vy},{omega},{d},{delta}\n"));
    }
    out
}

/// Reads and parses the dataset at `path`.
pub fn load_csv(path: &Path) -> Result<Dataset, DataError> {
    let text = std::fs::read_to_string(path)
        .map_err(|error| DataError::Read { path: path.to_owned(), error })?;
    read_csv(path, &text)
}

/// Parses a dataset; `path` names the text in errors.
pub fn read_csv(path: &Path, text: &str) -> Result<Dataset, DataError> {
    let mut reader =
        Reader { path, header: None, ts: None, segments: Vec::new(), rows: Vec::new() };
    for (n, raw) in text.lines().enumerate() {
        reader.line(n + 1, raw)?;
    }
    reader.finish()
}

/// Checks that `data` can be fitted at all: at least `min_pairs` fit pairs, both inputs
/// varying over the fit samples, and the car moving. `path` names the data in errors.
pub fn check_for_fit(path: &Path, data: &Dataset, min_pairs: usize) -> Result<(), DataError> {
    let err = |column: &str, message: String| DataError::Data {
        path: path.to_owned(),
        column: column.to_owned(),
        message,
    };
    let (found, needed) = (data.pairs(Role::Fit).count(), min_pairs.max(1));
    if found < needed {
        return Err(err(
            "",
            format!(
                "too few samples to fit: {found} one-step pair(s) in `fit` segments, {needed} \
             needed; record longer or more fit segments"
            ),
        ));
    }
    let fit = || {
        data.samples
            .iter()
            .filter(|s| data.segments.get(s.segment).is_some_and(|g| g.role == Role::Fit))
    };
    for (i, column, lacks, remedy) in [
        (
            0,
            "d",
            "the drivetrain's Cm1, Cm2 cannot be separated from Cm3, Cm4",
            "vary the duty cycle d (launches at several d, coasting at d = 0)",
        ),
        (
            1,
            "delta",
            "the tyres are not excited laterally (Bf, Br, Cf, Cr, Df, Dr are not informed)",
            "vary the steering delta (steps, sweeps or weaving at several angles)",
        ),
    ] {
        let (lo, hi) = min_max(fit().map(|s| s.u[i]));
        if hi - lo < CONSTANT_TOL {
            return Err(err(
                column,
                format!(
                    "constant at {lo} over every fit sample, so {lacks}; add fit segments that \
                     {remedy}"
                ),
            ));
        }
    }
    let (_, max) = min_max(fit().map(|s| s.x[3]));
    if max <= MIN_VX {
        return Err(err(
            "vx",
            format!(
            "the car never exceeds {MIN_VX} m/s in the fit segments (max {max} m/s): nothing to \
             fit; add segments that drive faster"
        ),
        ));
    }
    Ok(())
}

fn min_max(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

/// The header: each required column's index among the fields, and the field count.
struct Header {
    index: [usize; 11],
    fields: usize,
}

/// A parsed row, with its place for later errors.
struct Row {
    line: usize,
    t_col: usize,
    sample: Sample,
}

/// The parser's state, line by line.
struct Reader<'a> {
    path: &'a Path,
    header: Option<Header>,
    /// The sample time and the line of its comment.
    ts: Option<(f64, usize)>,
    /// Each segment with the line that first named it.
    segments: Vec<(Segment, usize)>,
    rows: Vec<Row>,
}

impl Reader<'_> {
    fn at(&self, line: usize, col: usize, column: &str, message: String) -> DataError {
        let at = Location { path: self.path.to_owned(), line, col };
        DataError::At { at, column: column.to_owned(), message }
    }

    fn whole(&self, message: &str) -> DataError {
        DataError::Data {
            path: self.path.to_owned(),
            column: String::new(),
            message: message.into(),
        }
    }

    fn line(&mut self, line: usize, raw: &str) -> Result<(), DataError> {
        let t = raw.trim();
        if t.is_empty() {
            return Ok(());
        }
        if let Some(comment) = t.strip_prefix('#') {
            return self.comment(line, raw, comment);
        }
        if self.header.is_none() {
            self.header = Some(self.parse_header(line, raw)?);
        } else {
            let row = self.parse_row(line, raw)?;
            self.rows.push(row);
        }
        Ok(())
    }

    /// `# ts_s = 0.05`; other comments are ignored.
    fn comment(&mut self, line: usize, raw: &str, comment: &str) -> Result<(), DataError> {
        let Some((key, value)) = comment.split_once('=') else {
            return Ok(());
        };
        if key.trim() != TS_KEY {
            return Ok(());
        }
        let eq = raw.find('=').unwrap_or_default();
        let col =
            raw[..eq].chars().count() + 2 + value.chars().take_while(|c| c.is_whitespace()).count();
        let value = value.trim();
        match value.parse::<f64>() {
            Ok(ts) if ts.is_finite() && ts > 0.0 => {
                self.ts = Some((ts, line));
                Ok(())
            }
            Ok(_) => Err(self.at(
                line,
                col,
                TS_KEY,
                format!("the sample time must be > 0 s (got `{value}`)"),
            )),
            Err(_) => Err(self.at(line, col, TS_KEY, format!("`{value}` is not a number"))),
        }
    }

    fn parse_header(&self, line: usize, raw: &str) -> Result<Header, DataError> {
        let names: Vec<&str> = raw.split(',').map(str::trim).collect();
        let found: Vec<Option<usize>> =
            COLUMNS.iter().map(|c| names.iter().position(|n| n == c)).collect();
        let missing: Vec<&str> =
            COLUMNS.iter().zip(&found).filter(|(_, f)| f.is_none()).map(|(c, _)| *c).collect();
        if !missing.is_empty() {
            let (list, all) = (missing.join(", "), COLUMNS.join(","));
            return Err(self.at(
                line,
                1,
                "",
                format!("missing column(s) {list}; the header needs {all}"),
            ));
        }
        let index = std::array::from_fn(|i| found[i].unwrap_or_default());
        Ok(Header { index, fields: names.len() })
    }

    fn parse_row(&mut self, line: usize, raw: &str) -> Result<Row, DataError> {
        let Some(header) = &self.header else {
            return Err(self.whole("no header line"));
        };
        let fields = split_with_columns(raw);
        if fields.len() != header.fields {
            let (want, got) = (header.fields, fields.len());
            return Err(self.at(
                line,
                1,
                "",
                format!("expected {want} comma-separated fields as in the header, found {got}"),
            ));
        }
        let field: [(usize, &str); 11] = std::array::from_fn(|i| fields[header.index[i]]);
        let mut v = [0.0; 11];
        for i in (0..11).filter(|i| *i != 1 && *i != 2) {
            v[i] = self.number(line, field[i], COLUMNS[i])?;
        }
        let (role_col, role_text) = field[2];
        let role = match role_text {
            "fit" => Role::Fit,
            "validate" => Role::Validate,
            _ => {
                return Err(self.at(
                    line,
                    role_col,
                    "role",
                    format!("`{role_text}` is not a role; use `fit` or `validate`"),
                ))
            }
        };
        let segment = self.segment(line, role_col, field[1].1, role)?;
        let x = [v[3], v[4], v[5], v[6], v[7], v[8]];
        Ok(Row {
            line,
            t_col: field[0].0,
            sample: Sample { t: v[0], segment, x, u: [v[9], v[10]] },
        })
    }

    fn number(
        &self,
        line: usize,
        (col, text): (usize, &str),
        column: &str,
    ) -> Result<f64, DataError> {
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(self.at(
                line,
                col,
                column,
                format!(
                "`{text}` is not a finite number (rows with NaN or inf are not skipped: fix or \
                 cut the recording)"
            ),
            )),
            Err(_) => Err(self.at(line, col, column, format!("`{text}` is not a number"))),
        }
    }

    /// The index of segment `name`, added on first appearance; its role must not change.
    fn segment(
        &mut self,
        line: usize,
        col: usize,
        name: &str,
        role: Role,
    ) -> Result<usize, DataError> {
        let Some(i) = self.segments.iter().position(|(s, _)| s.name == name) else {
            self.segments.push((Segment { name: name.to_owned(), role }, line));
            return Ok(self.segments.len() - 1);
        };
        let (first, first_line) = (self.segments[i].0.role, self.segments[i].1);
        if first != role {
            let (r, f) = (role.name(), first.name());
            return Err(self.at(
                line,
                col,
                "role",
                format!(
                    "segment `{name}` is `{r}` here but `{f}` on line {first_line}; a segment has \
                 one role"
                ),
            ));
        }
        Ok(i)
    }

    /// Checks time and sample time over the rows and builds the dataset.
    fn finish(self) -> Result<Dataset, DataError> {
        if self.header.is_none() {
            return Err(self.whole("the file is empty: no header line and no data rows"));
        }
        if self.rows.is_empty() {
            return Err(self.whole("the file has a header but no data rows"));
        }
        let (ts, source) = match self.ts {
            Some((ts, line)) => (ts, format!("`# {TS_KEY}` on line {line}")),
            None => self.infer_ts().ok_or_else(|| {
                self.whole(
                    "no sample time: no `# ts_s = ...` comment and no two consecutive rows of one \
                     segment to infer it from",
                )
            })?,
        };
        self.check_times(ts, &source)?;
        Ok(Dataset {
            ts,
            segments: self.segments.into_iter().map(|(s, _)| s).collect(),
            samples: self.rows.into_iter().map(|r| r.sample).collect(),
        })
    }

    /// The step between the first two consecutive rows of one segment, and where it was seen.
    fn infer_ts(&self) -> Option<(f64, String)> {
        let w = self.rows.windows(2).find(|w| w[0].sample.segment == w[1].sample.segment)?;
        // A non-increasing step is reported by the time check, against any positive ts.
        let ts = Some(w[1].sample.t - w[0].sample.t).filter(|ts| *ts > 0.0).unwrap_or(1.0);
        Some((ts, format!("inferred from lines {} and {}", w[0].line, w[1].line)))
    }

    /// Time strictly increases; within a segment, rows are a whole number of `ts` apart.
    fn check_times(&self, ts: f64, source: &str) -> Result<(), DataError> {
        for w in self.rows.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let (step, pl) = (b.sample.t - a.sample.t, a.line);
            if step <= 0.0 {
                let (t, p) = (b.sample.t, a.sample.t);
                return Err(self.at(
                    b.line,
                    b.t_col,
                    "t",
                    format!("time {t} s does not increase (line {pl} has {p} s)"),
                ));
            }
            let n = (step / ts).round();
            let off = (step - n * ts).abs() > 1e-6 * ts.max(1.0) * n.max(1.0);
            if a.sample.segment == b.sample.segment && (n < 1.0 || off) {
                return Err(self.at(
                    b.line,
                    b.t_col,
                    "t",
                    format!(
                        "step {step} s from line {pl} is not a multiple of the sample time {ts} s \
                     ({source})"
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The fields of a CSV line (no quoting), trimmed, each with its 1-based column.
fn split_with_columns(raw: &str) -> Vec<(usize, &str)> {
    let mut col = 1;
    raw.split(',')
        .map(|f| {
            let lead = f.chars().take_while(|c| c.is_whitespace()).count();
            let out = (col + lead, f.trim());
            col += f.chars().count() + 1;
            out
        })
        .collect()
}

#[cfg(test)]
mod tests;
