//! The prediction model's transcendental curves as piecewise polynomials, to the last bits of
//! their formulas.
//!
//! A rollout of the prediction model is a chain of N stages in which each stage's lateral
//! dynamics wait for an `atan` (the slip angle, eq. 2), then another `atan` and a `sin` (the
//! tyre curve, eq. 1): with libm, most of a stage's latency and 40 % of the NMPC's time.
//! [`Piecewise`] replaces each of the two links by one table look-up and one polynomial of
//! degree 11 in Estrin's scheme (depth 4), within a few units in the last place of the formula
//! (tested here against libm). Outside its table the caller falls back to the formula. The
//! plant never uses these: it evaluates eqs. (1)–(2) with libm.

use super::pacejka;

/// Coefficients per piece: a polynomial of degree 11.
const COEFFS: usize = 12;

/// `1.5 · 2^52`: adding it to a number of magnitude below 2^51 rounds that number to an
/// integer, which then sits in the low bits of the sum.
const ROUND: f64 = 6755399441055744.0;

/// A smooth function on `|x| < (m + ½) h`, as polynomials on the 2m + 1 pieces of width `h`
/// centred on the multiples of `h`, each interpolating the function at its Chebyshev points.
/// The interpolation error falls with the degree like `(r/d)^12`, `r` the half-width and `d`
/// the distance to the function's nearest complex singularity; the callers' pieces have
/// `d/r` of 12 and 16, which leaves rounding as the only error (a few ulps, tested).
#[derive(Debug, Clone)]
pub struct Piecewise {
    h: f64,
    inv_h: f64,
    m: i64,
    /// Where the table ends: `(m + ½) h`.
    limit: f64,
    /// Per piece, the monomial coefficients in `w = x − i h`.
    pieces: Vec<[f64; COEFFS]>,
    /// Per piece, those of its derivative (the last one zero).
    slopes: Vec<[f64; COEFFS]>,
}

impl Piecewise {
    /// Tabulates `f` on the pieces of width `h` centred on `i h`, `|i| <= m`.
    pub fn new(f: impl Fn(f64) -> f64, h: f64, m: u32) -> Self {
        assert!(h > 0.0 && h.is_finite(), "a piecewise curve needs a piece width > 0");
        let m = i64::from(m);
        let pieces: Vec<[f64; COEFFS]> =
            (-m..=m).map(|i| interpolate(&f, i as f64 * h, 0.5 * h)).collect();
        let slopes = pieces
            .iter()
            .map(|c| {
                std::array::from_fn(
                    |k| if k + 1 < COEFFS { (k + 1) as f64 * c[k + 1] } else { 0.0 },
                )
            })
            .collect();
        Self { h, inv_h: 1.0 / h, m, limit: (m as f64 + 0.5) * h, pieces, slopes }
    }

    /// The index of the piece holding `x`, and `x` relative to its centre; none outside the
    /// table (or for NaN).
    #[inline(always)]
    fn locate(&self, x: f64) -> Option<(usize, f64)> {
        let inside = x.abs() < self.limit; // false for NaN
        if !inside {
            return None;
        }
        // i = round(x / h), by the ROUND trick: one multiply-add, no conversion instruction.
        let y = x.mul_add(self.inv_h, ROUND);
        let i = (y.to_bits() as i64).wrapping_sub(ROUND.to_bits() as i64);
        let w = (-(y - ROUND)).mul_add(self.h, x);
        // |x| < (m + ½) h, so |i| <= m up to a rounding at the very edge, which the callers'
        // `get` catches.
        Some(((i + self.m) as usize, w))
    }

    /// `f(x)`, or none outside the table.
    #[inline(always)]
    pub fn value(&self, x: f64) -> Option<f64> {
        let (i, w) = self.locate(x)?;
        Some(estrin(self.pieces.get(i)?, w))
    }

    /// `f'(x)` (the interpolant's slope), or none outside the table.
    #[inline(always)]
    pub fn slope(&self, x: f64) -> Option<f64> {
        let (i, w) = self.locate(x)?;
        Some(estrin(self.slopes.get(i)?, w))
    }
}

/// `Σ c_k w^k` in Estrin's scheme: four levels of multiply-adds instead of Horner's eleven,
/// for a chain whose latency is what counts. `mul_add` is one instruction where the CPU has
/// FMA and the caller is compiled for it ([`super::Prediction::rollout`]), a libm call
/// elsewhere; it rounds once either way, so the bits are the same.
#[inline(always)]
fn estrin(c: &[f64; COEFFS], w: f64) -> f64 {
    let w2 = w * w;
    let w4 = w2 * w2;
    let w8 = w4 * w4;
    let p0 = c[1].mul_add(w, c[0]);
    let p1 = c[3].mul_add(w, c[2]);
    let p2 = c[5].mul_add(w, c[4]);
    let p3 = c[7].mul_add(w, c[6]);
    let p4 = c[9].mul_add(w, c[8]);
    let p5 = c[11].mul_add(w, c[10]);
    let q0 = p1.mul_add(w2, p0);
    let q1 = p3.mul_add(w2, p2);
    let q2 = p5.mul_add(w2, p4);
    let r0 = q1.mul_add(w4, q0);
    q2.mul_add(w8, r0)
}

/// Monomial coefficients in `w = x − centre` of the polynomial of degree 11 that
/// interpolates `f` at the Chebyshev points of `[centre − r, centre + r]`.
fn interpolate(f: &impl Fn(f64) -> f64, centre: f64, r: f64) -> [f64; COEFFS] {
    use std::f64::consts::PI;
    let n = COEFFS as f64;
    let theta = |j: usize| PI * (j as f64 + 0.5) / n;
    // The values less f(centre): each coefficient's rounding error then scales with how much
    // f changes over the piece, not with f (ten times smaller or more here).
    let f0 = f(centre);
    let values: [f64; COEFFS] = std::array::from_fn(|j| f(centre + r * theta(j).cos()) - f0);
    // Chebyshev coefficients a_k of the interpolant in s = w / r.
    let mut a: [f64; COEFFS] = std::array::from_fn(|k| {
        let sum: f64 =
            values.iter().enumerate().map(|(j, v)| v * (k as f64 * theta(j)).cos()).sum();
        sum * if k == 0 { 1.0 } else { 2.0 } / n
    });
    a[0] += f0;
    // Σ a_k T_k(s) in monomials of s, by T_{k+1} = 2 s T_k − T_{k−1}.
    let mut monomial = [0.0; COEFFS];
    let (mut t_prev, mut t) = ([0.0; COEFFS], [0.0; COEFFS]);
    t_prev[0] = 1.0;
    t[1] = 1.0;
    for (k, ak) in a.iter().enumerate() {
        let tk = if k == 0 { t_prev } else { t };
        for (m, tj) in monomial.iter_mut().zip(tk) {
            *m += ak * tj;
        }
        if k >= 1 {
            let mut next = [0.0; COEFFS];
            for j in 0..COEFFS {
                next[j] = -t_prev[j] + if j > 0 { 2.0 * t[j - 1] } else { 0.0 };
            }
            t_prev = t;
            t = next;
        }
    }
    // s^k = w^k / r^k.
    let mut scale = 1.0;
    for m in monomial.iter_mut() {
        *m *= scale;
        scale /= r;
    }
    monomial
}

/// The curves of eqs. (1)–(2) the prediction model evaluates at every stage: `atan` of the
/// slip angles' tangent and each axle's tyre force `D sin(C atan(B α))`.
#[derive(Debug, Clone)]
pub struct Curves {
    atan: Piecewise,
    front: Tyre,
    rear: Tyre,
}

/// One axle's tyre curve: its table and its formula for the slip angles beyond it.
#[derive(Debug, Clone)]
struct Tyre {
    b: f64,
    c: f64,
    d: f64,
    table: Piecewise,
}

/// The tyre tables cover `|B α| < 8`: pieces 1/6 wide in `B α`, 48 each side of zero. The
/// curve's singularities are at `B α = ±i`, twelve half-widths away.
const TYRE_PIECE: f64 = 1.0 / 6.0;
const TYRE_PIECES: u32 = 48;
/// The `atan` table covers `|t| < 2`: pieces 1/8 wide, 16 each side (singularities at `±i`,
/// sixteen half-widths away).
const ATAN_PIECE: f64 = 0.125;
const ATAN_PIECES: u32 = 16;

impl Tyre {
    fn new(b: f64, c: f64, d: f64) -> Self {
        let table = Piecewise::new(|alpha| pacejka(b, c, d, alpha).0, TYRE_PIECE / b, TYRE_PIECES);
        Self { b, c, d, table }
    }

    #[inline(always)]
    fn force(&self, alpha: f64) -> f64 {
        self.table.value(alpha).unwrap_or_else(|| pacejka(self.b, self.c, self.d, alpha).0)
    }

    #[inline(always)]
    fn slope(&self, alpha: f64) -> f64 {
        self.table.slope(alpha).unwrap_or_else(|| pacejka(self.b, self.c, self.d, alpha).1)
    }
}

impl Curves {
    /// The tables for one vehicle's tyre parameters (eq. 1).
    pub fn new(p: &super::VehicleParams) -> Self {
        Self {
            atan: Piecewise::new(f64::atan, ATAN_PIECE, ATAN_PIECES),
            front: Tyre::new(p.bf, p.cf, p.df),
            rear: Tyre::new(p.br, p.cr, p.dr),
        }
    }

    /// `atan(t)`.
    #[inline(always)]
    pub fn atan(&self, t: f64) -> f64 {
        self.atan.value(t).unwrap_or_else(|| t.atan())
    }

    /// Front lateral force `Ffy(α_f)` of eq. (1).
    #[inline(always)]
    pub fn front(&self, alpha: f64) -> f64 {
        self.front.force(alpha)
    }

    /// Rear lateral force `Fry(α_r)` of eq. (1).
    #[inline(always)]
    pub fn rear(&self, alpha: f64) -> f64 {
        self.rear.force(alpha)
    }

    /// `dFfy/dα_f` and `dFry/dα_r`: the slopes of the same curves.
    #[inline(always)]
    pub fn slopes(&self, alpha_f: f64, alpha_r: f64) -> (f64, f64) {
        (self.front.slope(alpha_f), self.rear.slope(alpha_r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::VehicleParams;

    /// Largest error of `curve` against `exact` over a dense sweep of `[lo, hi]`, in units of
    /// the largest `|exact|` there.
    fn worst(curve: impl Fn(f64) -> f64, exact: impl Fn(f64) -> f64, lo: f64, hi: f64) -> f64 {
        let n = 200_000;
        let xs = (0..=n).map(|i| lo + (hi - lo) * i as f64 / n as f64);
        let scale = xs.clone().map(|x| exact(x).abs()).fold(0.0, f64::max);
        xs.map(|x| (curve(x) - exact(x)).abs()).fold(0.0, f64::max) / scale
    }

    #[test]
    fn the_curves_agree_with_their_formulas_to_a_few_ulps() {
        // The paper's tyres, and a car with the usual shape factors of full-size tyres.
        let other = VehicleParams {
            bf: 4.0,
            cf: 1.4,
            df: 60.0,
            br: 6.5,
            cr: 1.6,
            dr: 80.0,
            ..Default::default()
        };
        for p in [VehicleParams::default(), other] {
            check_curves(&p);
        }
    }

    fn check_curves(p: &VehicleParams) {
        let c = Curves::new(p);
        let eps = f64::EPSILON;
        let e = worst(|t| c.atan(t), f64::atan, -3.0, 3.0);
        assert!(e <= 4.0 * eps, "atan: {e:e}");
        for (b, cc, d, name) in [(p.bf, p.cf, p.df, "front"), (p.br, p.cr, p.dr, "rear")] {
            let exact = |a: f64| d * (cc * (b * a).atan()).sin();
            let curve = |a: f64| if name == "front" { c.front(a) } else { c.rear(a) };
            let e = worst(curve, exact, -12.0 / b, 12.0 / b);
            assert!(e <= 8.0 * eps, "{name} tyre: {e:e}");
            let slope = |a: f64| {
                let (f, r) = c.slopes(a, a);
                if name == "front" {
                    f
                } else {
                    r
                }
            };
            let exact_slope = |a: f64| {
                let ba = b * a;
                d * (cc * ba.atan()).cos() * cc * b / (1.0 + ba * ba)
            };
            let e = worst(slope, exact_slope, -12.0 / b, 12.0 / b);
            assert!(e <= 1e-12, "{name} tyre slope: {e:e}");
        }
    }

    #[test]
    fn outside_the_tables_the_formulas_answer() {
        let p = VehicleParams::default();
        let c = Curves::new(&p);
        for t in [-1e6, -2.1, 2.07, 7.5, f64::INFINITY] {
            assert_eq!(c.atan(t), t.atan());
        }
        assert!(c.atan(f64::NAN).is_nan());
        let far = 20.0 / p.br;
        assert_eq!(c.rear(far), p.dr * (p.cr * (p.br * far).atan()).sin());
    }
}
