//! Which parameters or combinations the data cannot separate, and which segments inform them.
//!
//! The method works on the noise-weighted Jacobian of the one-step residuals at the optimum,
//! taken in `ln ζ` (column `j` scaled by `ζ_j`: the sensitivity to a relative change). Its
//! SVD `J = U S Vᵀ` gives the covariance of `ln ζ` as `V S⁻² Vᵀ`; since the residuals are
//! already divided by their noise, `1 / s_i` is the standard deviation of `ln ζ` along the
//! right-singular vector `v_i`, i.e. roughly a relative standard deviation.
//!
//! - A direction is *weak* when `1 / s_i` exceeds [`WEAK_SIGMA_LOG`] (5 %). Its
//!   `informed_by` ranks the segments by their share of `‖J_seg v_i‖²`: where the little
//!   information along it comes from, hence what to drive more of.
//! - Parameters with a component above [`ENTANGLED`] in a common weak direction form a
//!   *group*. In a group with `k` weak directions, the `|G| − k` well-determined combinations
//!   span the group's coordinate subspace minus the weak directions; they are rotated to the
//!   principal axes of the information there (the best determined first) and written as
//!   exponents of `Π ζ^e`, the largest `|e|` scaled to 1 and exponents below
//!   [`TINY_EXPONENT`] zeroed. A group with `|G| = k` (Cm2 alone, whose effect on the
//!   prediction is ~1e-7 of Cm1's) has no combination: it is simply not determined.
//! - A parameter in no group whose own relative standard error is below [`WEAK_SIGMA_LOG`]
//!   is *determined*. A parameter can be in no group and still not determined: a component
//!   below [`ENTANGLED`] in a very weak direction is enough (Br, 0.007 of the Cr–Dr direction
//!   whose `1 / s` is 57, is ±40 % with noisy data); the summary names that direction.
//!
//! With the paper's small shape factors (Cf ≈ 0.086, Cr ≈ 0.134) `D sin(C atan(Bα)) ≈
//! D C atan(Bα)`: the split between C and D is the `(C atan)² / 6 < 0.7 %` curvature of the
//! sine. Measured on the synthetic programmes of the tests: with slaloms and steering
//! reversals to large slip, Cf·Df (±0.26 %) and Cr·Dr (±1.1 %) with the default noise, Bf
//! too (±0.5 %) without noise; with mild driving (0.02 rad) only Bf·Cf·Df and Br·Cr·Dr; Cm1,
//! Cm3, Cm4 always; Cm2 never.

use nalgebra::DMatrix;
use serde::Serialize;

use super::{NZ, ZETA_LABELS};

/// A direction is weak when the data's standard deviation of `ln ζ` along it exceeds this.
pub const WEAK_SIGMA_LOG: f64 = 0.05;
/// A parameter takes part in a weak direction when its component exceeds this.
pub const ENTANGLED: f64 = 0.2;
/// Exponents of a combination below this (after scaling the largest to 1) are zeroed.
pub const TINY_EXPONENT: f64 = 0.02;
/// Singular values are floored at this fraction of the largest in covariances.
const SINGULAR_FLOOR: f64 = 1e-12;

/// A direction in `ln ζ` along which the data hardly change the prediction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WeakDirection {
    /// Unit vector in `ln ζ`.
    pub direction: [f64; NZ],
    /// Standard deviation of the data's estimate along it (in `ln ζ`: ~relative).
    pub sigma_log: f64,
    /// The segments that inform it most: name and share of the information along it.
    pub informed_by: Vec<(String, f64)>,
}

/// A well-determined product `Π ζ_i^e_i` of parameters that are not determined one by one.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Combination {
    pub exponents: [f64; NZ],
    pub value: f64,
    pub rel_std_err: f64,
}

/// Parameters entangled by weak directions, with what the data say about them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    /// Indices into ζ.
    pub members: Vec<usize>,
    /// Indices into [`Identifiability::weak`].
    pub weak: Vec<usize>,
    /// Indices into [`Identifiability::combinations`].
    pub combinations: Vec<usize>,
}

/// The identifiability report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Identifiability {
    /// Singular values of the weighted sensitivity matrix in `ln ζ`, largest first.
    pub singular_values: Vec<f64>,
    pub weak: Vec<WeakDirection>,
    pub combinations: Vec<Combination>,
    /// Each parameter determined on its own, once the position along the weak directions is
    /// fixed: in no group, and `rel_std_err_given` below [`WEAK_SIGMA_LOG`].
    pub determined: [bool; NZ],
    /// Relative standard error of each parameter on its own (std of `ln ζ_j`).
    pub rel_std_err: [f64; NZ],
    /// The same without the weak directions' share: a parameter with a small component in a
    /// very weak direction (Bf in the Cf–Df one) is pinned by the data once the split along
    /// that direction is fixed, and only then.
    pub rel_std_err_given: [f64; NZ],
    pub groups: Vec<Group>,
}

impl Combination {
    /// `Π ζ_i^e_i` at `zeta`.
    pub fn of(&self, zeta: &[f64; NZ]) -> f64 {
        (0..NZ)
            .filter(|&i| self.exponents[i] != 0.0)
            .map(|i| zeta[i].powf(self.exponents[i]))
            .product()
    }

    /// `Cf·Df`, or `Bf^1.00·Cf^0.98·Df^1.00` when an exponent is not 1.
    pub fn label(&self) -> String {
        let used: Vec<usize> = (0..NZ).filter(|&i| self.exponents[i] != 0.0).collect();
        let unit = used.iter().all(|&i| (self.exponents[i] - 1.0).abs() < 0.005);
        let term = |&i: &usize| match unit {
            true => ZETA_LABELS[i].to_owned(),
            false => format!("{}^{:.2}", ZETA_LABELS[i], self.exponents[i]),
        };
        used.iter().map(term).collect::<Vec<_>>().join("·")
    }
}

/// The report from the weighted Jacobian in `ln ζ` (`3 × pairs` rows), the segment of each
/// row (an index into `segment_names`) and the fitted ζ.
pub fn analyse(
    j_log: &DMatrix<f64>,
    row_segment: &[usize],
    segment_names: &[String],
    zeta: &[f64; NZ],
) -> Identifiability {
    let svd = j_log.clone().svd(false, true);
    let s: Vec<f64> = svd.singular_values.iter().copied().collect();
    let v: Vec<[f64; NZ]> = match &svd.v_t {
        Some(v_t) => (0..s.len()).map(|k| std::array::from_fn(|i| v_t[(k, i)])).collect(),
        None => Vec::new(),
    };
    let floor = SINGULAR_FLOOR * s.first().copied().unwrap_or(0.0).max(f64::MIN_POSITIVE);
    let cov = |a: &[f64; NZ], b: &[f64; NZ]| -> f64 {
        v.iter().zip(&s).map(|(vk, sk)| dot(vk, a) * dot(vk, b) / sk.max(floor).powi(2)).sum()
    };
    let rel_std_err: [f64; NZ] = std::array::from_fn(|i| cov(&unit(i), &unit(i)).sqrt());

    let weak_idx: Vec<usize> = (0..s.len()).filter(|&k| s[k] * WEAK_SIGMA_LOG < 1.0).collect();
    // The covariance without the weak directions: what the data say once the position along
    // them is fixed (by the start, a prior, or a convention).
    let rel_std_err_given: [f64; NZ] = std::array::from_fn(|i| {
        let strong = (0..s.len()).filter(|k| !weak_idx.contains(k));
        strong.map(|k| (v[k][i] / s[k]).powi(2)).sum::<f64>().sqrt()
    });
    let weak: Vec<WeakDirection> = weak_idx
        .iter()
        .map(|&k| WeakDirection {
            direction: canonical_sign(v[k]),
            sigma_log: 1.0 / s[k],
            // Along a null direction (a parameter at zero) nothing informs it: J v is round-off.
            informed_by: match s[k] > floor {
                true => informed_by(j_log, row_segment, segment_names, &v[k]),
                false => Vec::new(),
            },
        })
        .collect();

    let mut combinations = Vec::new();
    let mut groups = group(&weak);
    for g in &mut groups {
        for e in combinations_of(j_log, g, &weak) {
            let var = cov(&e, &e);
            let c = Combination { exponents: e, value: 0.0, rel_std_err: var.sqrt() };
            g.combinations.push(combinations.len());
            combinations.push(Combination { value: c.of(zeta), ..c });
        }
    }
    let grouped = |i: usize| groups.iter().any(|g| g.members.contains(&i));
    let determined = std::array::from_fn(|i| !grouped(i) && rel_std_err_given[i] < WEAK_SIGMA_LOG);
    Identifiability {
        singular_values: s,
        weak,
        combinations,
        determined,
        rel_std_err,
        rel_std_err_given,
        groups,
    }
}

fn dot(a: &[f64; NZ], b: &[f64; NZ]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn unit(i: usize) -> [f64; NZ] {
    std::array::from_fn(|j| f64::from(u8::from(i == j)))
}

/// `v` or `−v`, whichever has its largest component positive.
fn canonical_sign(v: [f64; NZ]) -> [f64; NZ] {
    let big = v.iter().copied().fold(0.0, |m: f64, x| if x.abs() > m.abs() { x } else { m });
    if big < 0.0 {
        v.map(|x| -x)
    } else {
        v
    }
}

/// Segments by their share of `‖J_seg v‖²`, largest first (empty when `J v = 0`).
fn informed_by(
    j: &DMatrix<f64>,
    row_segment: &[usize],
    names: &[String],
    v: &[f64; NZ],
) -> Vec<(String, f64)> {
    let mut per = vec![0.0; names.len()];
    for (r, &seg) in row_segment.iter().enumerate().take(j.nrows()) {
        let jv: f64 = (0..NZ).map(|i| j[(r, i)] * v[i]).sum();
        if let Some(p) = per.get_mut(seg) {
            *p += jv * jv;
        }
    }
    let total: f64 = per.iter().sum();
    if total <= 0.0 || !total.is_finite() {
        return Vec::new();
    }
    let mut shares: Vec<(String, f64)> = names
        .iter()
        .zip(&per)
        .filter(|(_, p)| **p > 0.0)
        .map(|(n, p)| (n.clone(), p / total))
        .collect();
    shares.sort_by(|a, b| b.1.total_cmp(&a.1));
    shares
}

/// Groups of parameters joined by weak directions (union of their entangled components).
fn group(weak: &[WeakDirection]) -> Vec<Group> {
    let mut label: [usize; NZ] = std::array::from_fn(|i| i);
    for w in weak {
        let members: Vec<usize> = (0..NZ).filter(|&i| w.direction[i].abs() > ENTANGLED).collect();
        for &m in members.iter().skip(1) {
            let (from, to) = (label[m], label[members[0]]);
            label.iter_mut().filter(|l| **l == from).for_each(|l| *l = to);
        }
    }
    let mut groups: Vec<Group> = Vec::new();
    for (k, w) in weak.iter().enumerate() {
        let lead = (0..NZ)
            .max_by(|&a, &b| w.direction[a].abs().total_cmp(&w.direction[b].abs()))
            .unwrap_or(0);
        let members: Vec<usize> = (0..NZ).filter(|&i| label[i] == label[lead]).collect();
        match groups.iter_mut().find(|g| g.members == members) {
            Some(g) => g.weak.push(k),
            None => groups.push(Group { members, weak: vec![k], combinations: Vec::new() }),
        }
    }
    groups
}

/// The group's well-determined combinations: an orthonormal basis of its coordinate
/// subspace orthogonal to its weak directions, rotated to the principal axes of the
/// information there, as normalised exponents.
fn combinations_of(j_log: &DMatrix<f64>, g: &Group, weak: &[WeakDirection]) -> Vec<[f64; NZ]> {
    let n = g.members.len();
    let w = DMatrix::from_fn(n, g.weak.len(), |r, c| weak[g.weak[c]].direction[g.members[r]]);
    // Projector onto the complement of span(w) inside the group's coordinates.
    let q = w.svd(true, false);
    let rank = q.singular_values.iter().filter(|&&x| x > 1e-6).count();
    let mut p = DMatrix::<f64>::identity(n, n);
    if let Some(u) = &q.u {
        for k in 0..rank {
            p -= u.column(k) * u.column(k).transpose();
        }
    }
    let eig = p.symmetric_eigen();
    let basis: Vec<usize> = (0..n).filter(|&k| eig.eigenvalues[k] > 0.5).collect();
    if basis.is_empty() {
        return Vec::new();
    }
    let b = DMatrix::from_fn(n, basis.len(), |r, c| eig.eigenvectors[(r, basis[c])]);
    let jg = DMatrix::from_fn(j_log.nrows(), n, |r, c| j_log[(r, g.members[c])]);
    let rot = (jg * &b).svd(false, true);
    let Some(v_t) = rot.v_t else { return Vec::new() };
    (0..basis.len())
        .map(|k| {
            let local = &b * v_t.row(k).transpose();
            let mut e = [0.0; NZ];
            for (r, &i) in g.members.iter().enumerate() {
                e[i] = local[r];
            }
            normalised(e)
        })
        .collect()
}

/// Largest `|e|` scaled to 1 (and positive), tiny exponents zeroed.
fn normalised(e: [f64; NZ]) -> [f64; NZ] {
    let big = canonical_sign(e).iter().copied().fold(0.0, f64::max);
    let e = canonical_sign(e).map(|x| x / big);
    e.map(|x| if x.abs() < TINY_EXPONENT { 0.0 } else { x })
}

impl Identifiability {
    /// Plain-English lines: what is not separable, which combinations are determined, and
    /// which segments inform the weak directions.
    pub fn summary(&self) -> Vec<String> {
        let mut lines: Vec<String> = self.groups.iter().map(|g| self.group_line(g)).collect();
        let leaky = |i: usize| self.rel_std_err[i] >= WEAK_SIGMA_LOG;
        let alone: Vec<usize> = (0..NZ).filter(|&i| self.determined[i] && !leaky(i)).collect();
        if !alone.is_empty() {
            let items: Vec<String> = alone
                .iter()
                .map(|&i| format!("{} ({})", ZETA_LABELS[i], pm(self.rel_std_err[i])))
                .collect();
            lines.push(format!("Determined on their own: {}.", items.join(", ")));
        }
        for i in (0..NZ).filter(|&i| self.determined[i] && leaky(i)) {
            lines.push(format!(
                "{} is determined ({}) once the split along the weak directions is fixed; on its own {}{}.",
                ZETA_LABELS[i],
                pm(self.rel_std_err_given[i]),
                pm(self.rel_std_err[i]),
                self.leak_line(i)
            ));
        }
        for i in (0..NZ)
            .filter(|&i| !self.determined[i] && !self.groups.iter().any(|g| g.members.contains(&i)))
        {
            lines.push(format!(
                "{} is not determined on its own ({}){}.",
                ZETA_LABELS[i],
                pm(self.rel_std_err[i]),
                self.leak_line(i)
            ));
        }
        lines
    }

    /// ", mostly through its small part in the Cr–Dr direction" when one weak direction
    /// gives parameter `i` most of its variance.
    fn leak_line(&self, i: usize) -> String {
        // As in the covariance: singular values floored, so a zero one is not infinitely weak.
        let cap = 1.0
            / (SINGULAR_FLOOR * self.singular_values.first().copied().unwrap_or(1.0))
                .max(f64::MIN_POSITIVE);
        let part = |w: &WeakDirection| (w.direction[i] * w.sigma_log.min(cap)).powi(2);
        let Some(w) = self.weak.iter().max_by(|a, b| part(a).total_cmp(&part(b))) else {
            return String::new();
        };
        if part(w) <= 0.5 * self.rel_std_err[i].powi(2) {
            return String::new();
        }
        let names: Vec<&str> =
            (0..NZ).filter(|&j| w.direction[j].abs() > ENTANGLED).map(|j| ZETA_LABELS[j]).collect();
        format!(", mostly through its small part in the weak {} direction", names.join("–"))
    }

    fn group_line(&self, g: &Group) -> String {
        let names =
            and_list(&g.members.iter().map(|&i| ZETA_LABELS[i].to_owned()).collect::<Vec<_>>());
        let informed = self.informed_line(g);
        if g.combinations.is_empty() {
            let worst = g.weak.iter().map(|&k| self.weak[k].sigma_log).fold(0.0, f64::max);
            let verb = if g.members.len() == 1 { "is" } else { "are" };
            return format!(
                "{names} {verb} not determined by these data ({} along the weakest direction){informed}.",
                pm(worst)
            );
        }
        let combos: Vec<String> = g
            .combinations
            .iter()
            .map(|&c| {
                format!(
                    "{} ({})",
                    self.combinations[c].label(),
                    pm(self.combinations[c].rel_std_err)
                )
            })
            .collect();
        let verb = if combos.len() == 1 { "is" } else { "are" };
        format!(
            "{names} are not separable by these data: only {} {verb} determined{informed}.",
            and_list(&combos)
        )
    }

    /// "; informed most by segments a (40 %), b (20 %), c (10 %)", averaged over the group's
    /// weak directions.
    fn informed_line(&self, g: &Group) -> String {
        let mut shares: Vec<(String, f64)> = Vec::new();
        for &k in &g.weak {
            for (name, share) in &self.weak[k].informed_by {
                match shares.iter_mut().find(|(n, _)| n == name) {
                    Some((_, s)) => *s += share / g.weak.len() as f64,
                    None => shares.push((name.clone(), share / g.weak.len() as f64)),
                }
            }
        }
        shares.sort_by(|a, b| b.1.total_cmp(&a.1));
        let top: Vec<String> =
            shares.iter().take(3).map(|(n, s)| format!("{n} ({:.0} %)", 100.0 * s)).collect();
        match top.is_empty() {
            true => String::new(),
            false => format!("; informed most by segments {}", top.join(", ")),
        }
    }
}

/// `±0.31 %`, `±4.2 %`, `±120 %`.
fn pm(rel: f64) -> String {
    let p = 100.0 * rel;
    match p {
        p if !p.is_finite() || p > 1e6 => "±∞".to_owned(),
        p if p < 1.0 => format!("±{p:.2} %"),
        p if p < 10.0 => format!("±{p:.1} %"),
        p => format!("±{p:.0} %"),
    }
}

/// `a`, `a and b`, `a, b and c`.
fn and_list(items: &[String]) -> String {
    match items {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}
