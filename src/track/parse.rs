//! Reading the F1TENTH centre-line CSV (`x_m,y_m,w_tr_right_m,w_tr_left_m`), with errors that
//! name the line and the field, so that a user can fix a track file without reading our code.

/// The four columns of a row, in file order.
pub const FIELDS: [&str; 4] = ["x_m", "y_m", "w_tr_right_m", "w_tr_left_m"];

/// Two consecutive points closer than this (m) make a zero-length segment: no heading.
const DUPLICATE_TOL: f64 = 1e-6;

/// Longest centre line accepted (m), closing segment included. A 1:10 track is tens to a few
/// hundred metres; the bound keeps the resampled track (10 samples a metre) within memory
/// whatever a file's numbers say (a coordinate of 1e300 would otherwise ask for more samples
/// than there are addresses).
pub const MAX_LENGTH_M: f64 = 20_000.0;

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
    #[error(
        "line {line}: the centre line crosses itself: the segment from line {line} to line \
         {line_next} meets the one from line {other} to line {other_next} near \
         ({x:.3}, {y:.3}); a track must be a simple loop"
    )]
    SelfIntersecting {
        line: usize,
        line_next: usize,
        other: usize,
        other_next: usize,
        x: f64,
        y: f64,
    },
    #[error(
        "the centre line is {length:.1} m long, more than the {max} m a track may be; are the \
         coordinates in metres?"
    )]
    TooLong { length: f64, max: f64 },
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
    let length = rows.windows(2).map(|w| dist(w[0].p, w[1].p)).sum::<f64>() + gap;
    if length > MAX_LENGTH_M {
        return Err(TrackError::TooLong { length, max: MAX_LENGTH_M });
    }
    Ok(rows)
}

/// Refuses a closed polyline that meets itself anywhere but where consecutive segments join:
/// a figure eight, a loop drawn twice, a spur. Run on the rows after the seam is closed (the
/// paper's files overlap their own start by a few centimetres, which the seam fix removes).
///
/// A sweep over the segments sorted by their smallest x: each is tested only against those
/// whose x range overlaps its own, which on a track is a handful, not all `n` (the paper's
/// 1000-row files take well under a millisecond). The first meeting found is reported, its
/// earlier line first.
pub(super) fn check_simple(rows: &[Row]) -> Result<(), TrackError> {
    let n = rows.len();
    let seg = |i: usize| (rows[i].p, rows[(i + 1) % n].p);
    let mut order: Vec<usize> = (0..n).collect();
    let xmin = |i: usize| seg(i).0[0].min(seg(i).1[0]);
    order.sort_by(|&a, &b| xmin(a).total_cmp(&xmin(b)));
    for (k, &i) in order.iter().enumerate() {
        let (a, b) = seg(i);
        let xmax = a[0].max(b[0]);
        for &j in &order[k + 1..] {
            if xmin(j) > xmax {
                break;
            }
            let adjacent = (i + 1) % n == j || (j + 1) % n == i;
            if adjacent {
                continue;
            }
            let (c, d) = seg(j);
            if let Some(at) = meeting(a, b, c, d) {
                let (i, j) = (i.min(j), i.max(j));
                return Err(TrackError::SelfIntersecting {
                    line: rows[i].line,
                    line_next: rows[(i + 1) % n].line,
                    other: rows[j].line,
                    other_next: rows[(j + 1) % n].line,
                    // + 0.0: no "-0.000" in the message.
                    x: at[0] + 0.0,
                    y: at[1] + 0.0,
                });
            }
        }
    }
    Ok(())
}

/// A point the segments `ab` and `cd` share, if they meet (crossing, touching, or lying on
/// each other).
fn meeting(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> Option<[f64; 2]> {
    let cross = |o: [f64; 2], p: [f64; 2], q: [f64; 2]| {
        (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])
    };
    let within = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        r[0] >= p[0].min(q[0])
            && r[0] <= p[0].max(q[0])
            && r[1] >= p[1].min(q[1])
            && r[1] <= p[1].max(q[1])
    };
    let (d1, d2) = (cross(c, d, a), cross(c, d, b));
    let (d3, d4) = (cross(a, b, c), cross(a, b, d));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        let t = d1 / (d1 - d2);
        return Some([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
    }
    // Touching or collinear: an end point on the other segment.
    [(d1, a, c, d), (d2, b, c, d), (d3, c, a, b), (d4, d, a, b)]
        .into_iter()
        .find(|&(o, p, q, r)| o == 0.0 && within(q, r, p))
        .map(|(_, p, _, _)| p)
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

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(text: &str) -> Vec<Row> {
        parse_rows(text).unwrap()
    }

    #[test]
    fn a_figure_eight_is_refused_at_its_crossing() {
        // Two lobes through the origin: the segment of line 2 crosses the one of line 6.
        let eight = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n-2,-1,0.5,0.5\n2,1,0.5,0.5\n3,0,0.5,0.5\n2,-1,0.5,0.5\n-2,1,0.5,0.5\n-3,0,0.5,0.5\n";
        let err = check_simple(&rows(eight)).unwrap_err();
        let text = err.to_string();
        assert!(text.starts_with("line 2: the centre line crosses itself"), "{text}");
        assert!(
            text.contains("from line 2 to line 3") && text.contains("from line 5 to line 6"),
            "{text}"
        );
        assert!(text.contains("near (0.000, 0.000)"), "{text}");
    }

    #[test]
    fn a_simple_loop_passes_and_a_loop_touching_itself_does_not() {
        let square = "0,0,1,1\n4,0,1,1\n4,4,1,1\n0,4,1,1\n";
        assert_eq!(check_simple(&rows(square)), Ok(()));
        // A vertex of the far side lands on the first segment.
        let touch = "0,0,1,1\n4,0,1,1\n4,4,1,1\n2,0,1,1\n0,4,1,1\n";
        let err = check_simple(&rows(touch)).unwrap_err().to_string();
        assert!(err.contains("crosses itself") && err.contains("near (2.000, 0.000)"), "{err}");
    }

    #[test]
    fn a_track_of_absurd_size_is_refused_before_it_is_resampled() {
        let huge = "0,0,1,1\n1e300,0,1,1\n1e300,1e300,1,1\n0,1e300,1,1\n";
        assert!(matches!(
            parse_rows(huge),
            Err(TrackError::LoopNotClosed { .. }) | Err(TrackError::TooLong { .. })
        ));
        let big = "0,0,1,1\n6000,0,1,1\n6000,6000,1,1\n0,6000,1,1\n";
        let err = parse_rows(big).unwrap_err().to_string();
        assert!(err.contains("24000.0 m long"), "{err}");
    }
}
