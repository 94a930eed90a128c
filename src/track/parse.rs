//! Reading the F1TENTH centre-line CSV (`x_m,y_m,w_tr_right_m,w_tr_left_m`), with errors that
//! name the line and the field, so that a user can fix a track file without reading our code.

/// The four columns of a row, in file order.
pub const FIELDS: [&str; 4] = ["x_m", "y_m", "w_tr_right_m", "w_tr_left_m"];

/// Two consecutive points closer than this (m) make a zero-length segment: no heading.
const DUPLICATE_TOL: f64 = 1e-6;

/// Why a track could not be built. Line numbers are 1-based lines of the text as given
/// (comments and blank lines count).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    #[error(
        "line {line}: expected 4 comma-separated fields x_m,y_m,w_tr_right_m,w_tr_left_m, \
         found {found}: `{text}`"
    )]
    FieldCount { line: usize, found: usize, text: String },
    #[error("line {line}, field {field}: `{text}` is not a number")]
    NotANumber { line: usize, field: &'static str, text: String },
    #[error("line {line}, field {field}: {value} is not a finite number")]
    NonFinite { line: usize, field: &'static str, value: f64 },
    #[error("line {line}, field {field}: the track width must be > 0 m (got {value})")]
    NonPositiveWidth { line: usize, field: &'static str, value: f64 },
    #[error(
        "line {line}: point ({x}, {y}) repeats the point of line {previous_line}, a \
         zero-length segment; remove one of the two rows"
    )]
    DuplicatePoint { line: usize, previous_line: usize, x: f64, y: f64 },
    #[error(
        "line {line}: the last point repeats the first (line {first_line}); the loop closes \
         implicitly, remove the last row"
    )]
    RepeatedFirstPoint { line: usize, first_line: usize },
    #[error("a track needs at least 4 distinct points, found {found}")]
    TooFewPoints { found: usize },
    #[error(
        "the loop does not close: the last point (line {line}) is {gap:.3} m from the first \
         (line {first_line}), more than the {limit:.3} m allowed (5 x the median sample \
         spacing, at least 0.5 m); is the file complete?"
    )]
    LoopNotClosed { line: usize, first_line: usize, gap: f64, limit: f64 },
    #[error("the resampling spacing must be a finite number > 0 m (got {value})")]
    BadSpacing { value: f64 },
    #[error(
        "the resampling spacing {spacing} m is too coarse for a {length:.3} m loop: it leaves \
         fewer than 4 samples"
    )]
    SpacingTooCoarse { spacing: f64, length: f64 },
}

/// One data row of the file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Row {
    pub line: usize,
    pub p: [f64; 2],
    pub w_right: f64,
    pub w_left: f64,
}

/// Parses and validates the rows: 4 finite numbers each, positive widths, no zero-length
/// segment (including the implicit closing one), at least 4 points, and a loop that closes.
pub(super) fn parse_rows(text: &str) -> Result<Vec<Row>, TrackError> {
    let mut rows: Vec<Row> = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        let t = raw.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let row = parse_row(line, t)?;
        if let Some(prev) = rows.last() {
            if dist(prev.p, row.p) < DUPLICATE_TOL {
                return Err(TrackError::DuplicatePoint {
                    line,
                    previous_line: prev.line,
                    x: row.p[0],
                    y: row.p[1],
                });
            }
        }
        rows.push(row);
    }
    if rows.len() < 4 {
        return Err(TrackError::TooFewPoints { found: rows.len() });
    }
    let (first, last) = (rows[0], rows[rows.len() - 1]);
    let gap = dist(first.p, last.p);
    if gap < DUPLICATE_TOL {
        return Err(TrackError::RepeatedFirstPoint { line: last.line, first_line: first.line });
    }
    let limit = (5.0 * median_step(&rows)).max(0.5);
    if gap > limit {
        return Err(TrackError::LoopNotClosed {
            line: last.line,
            first_line: first.line,
            gap,
            limit,
        });
    }
    Ok(rows)
}

fn parse_row(line: usize, text: &str) -> Result<Row, TrackError> {
    let fields: Vec<&str> = text.split(',').map(str::trim).collect();
    if fields.len() != FIELDS.len() {
        return Err(TrackError::FieldCount { line, found: fields.len(), text: text.to_string() });
    }
    let mut v = [0.0; 4];
    for (k, f) in fields.iter().enumerate() {
        let field = FIELDS[k];
        let value: f64 = f.parse().map_err(|_| TrackError::NotANumber {
            line,
            field,
            text: (*f).to_string(),
        })?;
        if !value.is_finite() {
            return Err(TrackError::NonFinite { line, field, value });
        }
        v[k] = value;
    }
    for k in [2, 3] {
        if v[k] <= 0.0 {
            return Err(TrackError::NonPositiveWidth { line, field: FIELDS[k], value: v[k] });
        }
    }
    Ok(Row { line, p: [v[0], v[1]], w_right: v[2], w_left: v[3] })
}

/// Median length of the segments between consecutive rows (the closing one excluded): the
/// file's own sampling step, which sets what counts as an unclosed loop.
fn median_step(rows: &[Row]) -> f64 {
    let mut steps: Vec<f64> = rows.windows(2).map(|w| dist(w[0].p, w[1].p)).collect();
    steps.sort_by(f64::total_cmp);
    steps[steps.len() / 2]
}

pub(super) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}
