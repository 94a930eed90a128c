//! The box `ζ_lo ≤ ζ ≤ ζ_hi` of eq. (5): defaults wide around the paper's Table I, and a
//! TOML bounds file that narrows or widens them one parameter at a time.
//!
//! A bounds file holds optional keys named as [`ZETA_NAMES`], each a two-number array:
//!
//! ```toml
//! bf = [2.0, 30.0]
//! cm2 = [0, 0.5]
//! ```
//!
//! Missing keys keep the default. The file is read with toml_edit's `ImDocument`, which keeps
//! the byte span of every key, so each error names the file, the line and the key.

use std::ops::Range;
use std::path::{Path, PathBuf};

use toml_edit::{ImDocument, Item, Value};

use crate::sysid::fit::Bounds;
use crate::sysid::{NZ, ZETA_NAMES};

impl Default for Bounds {
    /// Physically wide bounds: every paper value lies well inside (a factor of 3 to 20 from
    /// either end), and none of them lets the tyre or drive forces change sign. The shape
    /// factors stay at or below 1, so that `C atan(Bα) ≤ π/2` and the lateral force grows
    /// with slip (with C up to 2 a start landed where the tyre loses grip past a peak and
    /// ended a thousand times worse than the others); a tyre with a peak needs a bounds file.
    fn default() -> Self {
        // bf, br, cf, cr, df, dr, cm1, cm2, cm3, cm4
        Self {
            lo: [1.0, 1.0, 0.01, 0.01, 10.0, 10.0, 1.0, 0.0, 0.0, 0.0],
            hi: [40.0, 40.0, 1.0, 1.0, 600.0, 600.0, 100.0, 1.0, 20.0, 5.0],
        }
    }
}

/// What is wrong with one key of a bounds file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundsProblem {
    #[error("unknown parameter (expected one of {})", ZETA_NAMES.join(", "))]
    Unknown,
    #[error("expected an array of two numbers `[lo, hi]`")]
    NotAPair,
    #[error("bounds must be finite numbers (got [{0}, {1}])")]
    NotFinite(f64, f64),
    #[error("the lower bound must be >= 0 (got {0}): ζ are stiffnesses, shapes, peaks and drive coefficients")]
    Negative(f64),
    #[error("the lower bound must be below the upper bound (got [{0}, {1}])")]
    Empty(f64, f64),
}

/// A bounds file that cannot be used, with where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundsError {
    #[error("{}:{line}: invalid TOML: {message}", file.display())]
    Syntax { file: PathBuf, line: usize, message: String },
    #[error("{}:{line}: `{key}`: {problem}", file.display())]
    Key { file: PathBuf, line: usize, key: String, problem: BoundsProblem },
}

impl Bounds {
    /// The default bounds with the keys of the TOML text `text` (read from `path`, which is
    /// only used in messages) replacing theirs.
    pub fn from_toml(path: &Path, text: &str) -> Result<Bounds, BoundsError> {
        let doc = ImDocument::parse(text).map_err(|e| BoundsError::Syntax {
            file: path.to_owned(),
            line: line_of(text, e.span().map_or(0, |s| s.start)),
            message: e.message().trim().to_owned(),
        })?;
        let mut bounds = Bounds::default();
        for (key, item) in doc.as_table().iter() {
            let span = doc.as_table().get_key_value(key).and_then(|(k, _)| k.span());
            let fail = |problem| BoundsError::Key {
                file: path.to_owned(),
                line: line_of(text, span.clone().map_or(0, |s: Range<usize>| s.start)),
                key: key.to_owned(),
                problem,
            };
            let i = ZETA_NAMES
                .iter()
                .position(|n| *n == key)
                .ok_or_else(|| fail(BoundsProblem::Unknown))?;
            let (lo, hi) = pair(item).ok_or_else(|| fail(BoundsProblem::NotAPair))?;
            check(lo, hi).map_err(fail)?;
            bounds.lo[i] = lo;
            bounds.hi[i] = hi;
        }
        Ok(bounds)
    }

    /// The first parameter whose bounds are not a usable interval, with why.
    pub fn check(&self) -> Result<(), (&'static str, BoundsProblem)> {
        (0..NZ).try_for_each(|i| check(self.lo[i], self.hi[i]).map_err(|p| (ZETA_NAMES[i], p)))
    }

    /// `zeta` clamped into the box.
    pub fn clamp(&self, zeta: &[f64; NZ]) -> [f64; NZ] {
        std::array::from_fn(|i| zeta[i].clamp(self.lo[i], self.hi[i]))
    }

    /// Whether `zeta` lies in the box.
    pub fn contains(&self, zeta: &[f64; NZ]) -> bool {
        (0..NZ).all(|i| (self.lo[i]..=self.hi[i]).contains(&zeta[i]))
    }
}

fn check(lo: f64, hi: f64) -> Result<(), BoundsProblem> {
    if !lo.is_finite() || !hi.is_finite() {
        Err(BoundsProblem::NotFinite(lo, hi))
    } else if lo < 0.0 {
        Err(BoundsProblem::Negative(lo))
    } else if lo >= hi {
        Err(BoundsProblem::Empty(lo, hi))
    } else {
        Ok(())
    }
}

/// `[lo, hi]` from an array of two numbers (integers or floats).
fn pair(item: &Item) -> Option<(f64, f64)> {
    let Some(Value::Array(a)) = item.as_value() else { return None };
    let number = |v: &Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
    match (a.len(), a.get(0), a.get(1)) {
        (2, Some(lo), Some(hi)) => Some((number(lo)?, number(hi)?)),
        _ => None,
    }
}

/// 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1
}
