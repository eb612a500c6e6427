//! Deterministic PCA and ridge regression on dense row-major `f64` data, with faer.
//!
//! Matrices cross this module's boundary as row-major slices (`x[i * d + j]` is row `i`,
//! column `j`), the layout of a C-contiguous NumPy array.
//!
//! # Determinism
//!
//! * Every faer call runs with [`Par::Seq`], and faer is built without rayon: no result depends
//!   on the thread count. Inputs are copied into faer-owned matrices first, so results do not
//!   depend on the caller's memory alignment either. Fits are therefore bit-identical on repeated
//!   calls with the same input on the same machine and build; across CPUs they may differ in the
//!   last bits (faer picks SIMD kernels and cache blocking at run time).
//! * Column means are fixed-order sums (rows in order) with one correction pass.
//! * [`project`] / [`predict`] (the `transform` / `predict` of a fitted model) do not use faer:
//!   each output entry is one sequential sum in column order (`sum_l a[i, l] * b[l, j]`, no
//!   FMA), rows in parallel. A saved model applied to the same rows gives the same bits on any
//!   machine and for any batch size or thread count.
//!
//! # PCA
//!
//! [`pca_fit`] centres the data by its column means and takes faer's thin SVD of the centred
//! data, `Xc = U S Vᵀ` (more accurate than an eigendecomposition of the covariance, which
//! squares the condition number). Components are the first `k` columns of `V` as rows;
//! `explained_variance[j] = S[j]² / (n - 1)` (ddof = 1, like scikit-learn).
//!
//! **Sign convention:** each component is flipped so that its entry of largest absolute value
//! is positive; on ties, the first (lowest-index) such entry decides. This is scikit-learn's
//! `svd_flip(..., u_based_decision=False)` rule, which `PCA` uses since 1.5.
//!
//! # Ridge
//!
//! [`ridge_fit`] has scikit-learn `Ridge(alpha, fit_intercept=True)` semantics: `x` and `y`
//! are centred by their column means, the intercept is not penalized, and
//! `(XcᵀXc + αI) W = XcᵀYc` is solved by a Cholesky factorization (for `d > n`, the equivalent
//! kernel form `W = Xcᵀ (XcXcᵀ + αI)⁻¹ Yc`, as scikit-learn does). The intercept is
//! `mean(y) - mean(x) @ W`. When the Cholesky factorization fails or its smallest pivot is below
//! `sqrt(eps)` times the largest diagonal entry (numerically singular or badly conditioned
//! normal equations, e.g. collinear columns at `alpha = 0`), the solve falls back to the thin SVD
//! of `Xc`: `W = V diag(s / (s² + α)) Uᵀ Yc`, dropping singular values `s <= max(n, d) · eps ·
//! s_max` (NumPy's `lstsq` cut-off) — at `alpha = 0` that is the minimum-norm least-squares
//! solution, `np.linalg.lstsq(Xc, Yc, rcond=None)`.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::matmul;
use faer::linalg::svd::{self, ComputeSvdVectors};
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

use crate::error::{require_finite, InvalidInput, Result};

/// Fitted principal components.
#[derive(Debug, Clone, PartialEq)]
pub struct Pca {
    /// Number of input features `d`.
    pub n_features: usize,
    /// Number of components `k`.
    pub n_components: usize,
    /// Column means of the training data, length `d`.
    pub mean: Vec<f64>,
    /// `k × d` row-major, orthonormal rows, signs fixed by the module's convention.
    pub components: Vec<f64>,
    /// Variance along each component (ddof = 1), length `k`, non-increasing.
    pub explained_variance: Vec<f64>,
}

impl Pca {
    /// `(x - mean) @ components.T` for `n` rows of `x` (`n × d` row-major); `n × k` row-major.
    pub fn transform(&self, x: &[f64], n: usize) -> Result<Vec<f64>> {
        project(x, n, &self.mean, &self.components)
    }
}

/// How [`ridge_fit`] solved the normal equations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RidgeSolver {
    /// Cholesky factorization of `XcᵀXc + αI` (or of the kernel `XcXcᵀ + αI` when `d > n`).
    Cholesky,
    /// Thin SVD of the centred data (the fallback for singular or ill-conditioned systems).
    Svd,
}

/// A fitted ridge regression.
#[derive(Debug, Clone, PartialEq)]
pub struct Ridge {
    /// Number of input features `d`.
    pub n_features: usize,
    /// Number of targets `m`.
    pub n_targets: usize,
    /// `d × m` row-major, so that predictions are `x @ coef + intercept`.
    pub coef: Vec<f64>,
    /// Length `m`.
    pub intercept: Vec<f64>,
    /// The solver that produced `coef`.
    pub solver: RidgeSolver,
}

impl Ridge {
    /// `x @ coef + intercept` for `n` rows of `x` (`n × d` row-major); `n × m` row-major.
    pub fn predict(&self, x: &[f64], n: usize) -> Result<Vec<f64>> {
        predict(x, n, &self.coef, &self.intercept)
    }
}

fn check_matrix(argument: &str, values: &[f64], rows: usize, cols: usize) -> Result<()> {
    let expected = rows
        .checked_mul(cols)
        .ok_or_else(|| InvalidInput::new(argument, format!("shape ({rows}, {cols}) is too large")))?;
    if values.len() != expected {
        return Err(InvalidInput::new(
            argument,
            format!("has {} values but shape ({rows}, {cols}) needs {expected}", values.len()),
        ));
    }
    require_finite(argument, values)
}

/// Column means of a row-major `n × d` matrix: fixed-order sums plus one correction pass
/// (`mean += sum(x - mean) / n`), which recovers most of the rounding of the first pass.
fn column_means(x: &[f64], n: usize, d: usize) -> Vec<f64> {
    let nf = n as f64;
    let mut mean = vec![0.0; d];
    for row in x.chunks_exact(d) {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += v;
        }
    }
    for m in &mut mean {
        *m /= nf;
    }
    let mut correction = vec![0.0; d];
    for row in x.chunks_exact(d) {
        for ((c, v), m) in correction.iter_mut().zip(row).zip(&mean) {
            *c += v - m;
        }
    }
    for (m, c) in mean.iter_mut().zip(&correction) {
        *m += c / nf;
    }
    mean
}

/// The centred data as a faer-owned (column-major, aligned) `n × d` matrix.
fn centred(x: &[f64], n: usize, d: usize, mean: &[f64]) -> Mat<f64> {
    Mat::from_fn(n, d, |i, j| x[i * d + j] - mean[j])
}

fn row_major(m: MatRef<'_, f64>) -> Vec<f64> {
    let (rows, cols) = m.shape();
    let mut out = Vec::with_capacity(rows * cols);
    for i in 0..rows {
        for j in 0..cols {
            out.push(m[(i, j)]);
        }
    }
    out
}

/// Singular values, thin `U` (when asked for) and thin `V`.
type ThinSvd = (Vec<f64>, Option<Mat<f64>>, Mat<f64>);

/// Thin SVD with `Par::Seq`: singular values (non-increasing), and optionally the thin `U`
/// (`n × r`) and `V` (`d × r`), `r = min(n, d)`.
fn thin_svd(a: MatRef<'_, f64>, want_u: bool, argument: &str) -> Result<ThinSvd> {
    let (n, d) = a.shape();
    let r = n.min(d);
    let mut s = Diag::<f64>::zeros(r);
    let mut u = if want_u { Some(Mat::<f64>::zeros(n, r)) } else { None };
    let mut v = Mat::<f64>::zeros(d, r);
    let compute_u = if want_u { ComputeSvdVectors::Thin } else { ComputeSvdVectors::No };
    let mut buffer =
        MemBuffer::new(svd::svd_scratch::<f64>(n, d, compute_u, ComputeSvdVectors::Thin, Par::Seq, Default::default()));
    svd::svd(
        a,
        s.as_mut(),
        u.as_mut().map(|u| u.as_mut()),
        Some(v.as_mut()),
        Par::Seq,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .map_err(|_| InvalidInput::new(argument, "the SVD did not converge"))?;
    let values: Vec<f64> = s.column_vector().iter().copied().collect();
    Ok((values, u, v))
}

/// Fit `k` principal components to the row-major `n × d` matrix `x`.
pub fn pca_fit(x: &[f64], n: usize, d: usize, k: usize) -> Result<Pca> {
    if n < 2 {
        return Err(InvalidInput::new("x", format!("PCA needs at least 2 samples (rows), got {n}")));
    }
    if d == 0 {
        return Err(InvalidInput::new("x", "has no features (columns)"));
    }
    check_matrix("x", x, n, d)?;
    if k == 0 {
        return Err(InvalidInput::new("k", "must be at least 1, got 0"));
    }
    if k > n.min(d) {
        return Err(InvalidInput::new(
            "k",
            format!("must be at most min(n_samples, n_features) = min({n}, {d}) = {}, got {k}", n.min(d)),
        ));
    }

    let mean = column_means(x, n, d);
    let xc = centred(x, n, d, &mean);
    let (s, _, v) = thin_svd(xc.as_ref(), false, "x")?;

    let mut components = Vec::with_capacity(k * d);
    for j in 0..k {
        let col = v.col(j);
        // Sign convention: the entry of largest magnitude is positive (first one on ties).
        let mut pivot = 0;
        for l in 1..d {
            if col[l].abs() > col[pivot].abs() {
                pivot = l;
            }
        }
        let sign = if col[pivot] < 0.0 { -1.0 } else { 1.0 };
        components.extend((0..d).map(|l| sign * col[l]));
    }
    let ddof = (n - 1) as f64;
    let explained_variance = s[..k].iter().map(|sv| sv * sv / ddof).collect();
    Ok(Pca { n_features: d, n_components: k, mean, components, explained_variance })
}

/// `(x - mean) @ components.T` for the row-major `n × d` matrix `x`, with `d = mean.len()` and
/// `components` row-major `k × d`; returns `n × k` row-major. Each entry is one sequential sum
/// over the `d` columns, so results do not depend on the batch, the thread count or the CPU.
pub fn project(x: &[f64], n: usize, mean: &[f64], components: &[f64]) -> Result<Vec<f64>> {
    let d = mean.len();
    if d == 0 {
        return Err(InvalidInput::new("mean", "is empty"));
    }
    require_finite("mean", mean)?;
    if components.is_empty() || !components.len().is_multiple_of(d) {
        return Err(InvalidInput::new(
            "components",
            format!("has {} values, not a positive multiple of n_features = {d}", components.len()),
        ));
    }
    require_finite("components", components)?;
    let k = components.len() / d;
    check_matrix("x", x, n, d)?;
    let mut out = vec![0.0; n * k];
    out.par_chunks_mut(k).zip(x.par_chunks(d)).for_each(|(dst, row)| {
        for (o, comp) in dst.iter_mut().zip(components.chunks_exact(d)) {
            let mut acc = 0.0;
            for l in 0..d {
                acc += (row[l] - mean[l]) * comp[l];
            }
            *o = acc;
        }
    });
    Ok(out)
}

/// `pca.transform(x, n)`.
pub fn pca_transform(pca: &Pca, x: &[f64], n: usize) -> Result<Vec<f64>> {
    pca.transform(x, n)
}

/// Smallest Cholesky pivot `L_ii²` must exceed `sqrt(eps) · max_i A_ii`, else the SVD is used.
fn well_conditioned(a_diag_max: f64, l: MatRef<'_, f64>) -> bool {
    let min_pivot = (0..l.nrows()).map(|i| l[(i, i)] * l[(i, i)]).fold(f64::INFINITY, f64::min);
    min_pivot.is_finite() && min_pivot > f64::EPSILON.sqrt() * a_diag_max
}

/// Solve `A X = B` in place for symmetric positive definite `A` (lower triangle read), with a
/// Cholesky factorization. `None` when it fails or `A` is too badly conditioned.
fn cholesky_solve(mut a: Mat<f64>, b: &mut Mat<f64>) -> Option<()> {
    let dim = a.nrows();
    let diag_max = (0..dim).map(|i| a[(i, i)]).fold(0.0, f64::max);
    let mut buffer = MemBuffer::new(
        llt::factor::cholesky_in_place_scratch::<f64>(dim, Par::Seq, Default::default())
            .or(llt::solve::solve_in_place_scratch::<f64>(dim, b.ncols(), Par::Seq)),
    );
    llt::factor::cholesky_in_place(
        a.as_mut(),
        Default::default(),
        Par::Seq,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .ok()?;
    if !well_conditioned(diag_max, a.as_ref()) {
        return None;
    }
    llt::solve::solve_in_place(a.as_ref(), b.as_mut(), Par::Seq, MemStack::new(&mut buffer));
    Some(())
}

/// Fit ridge regression of the row-major `n × m` targets `y` on the row-major `n × d` inputs
/// `x` with penalty `alpha >= 0` (scikit-learn `Ridge(alpha, fit_intercept=True)`).
pub fn ridge_fit(x: &[f64], n: usize, d: usize, y: &[f64], m: usize, alpha: f64) -> Result<Ridge> {
    if n == 0 {
        return Err(InvalidInput::new("x", "has no samples (rows)"));
    }
    if d == 0 {
        return Err(InvalidInput::new("x", "has no features (columns)"));
    }
    check_matrix("x", x, n, d)?;
    if m == 0 {
        return Err(InvalidInput::new("y", "has no targets (columns)"));
    }
    if !y.len().is_multiple_of(m) || y.len() / m != n {
        return Err(InvalidInput::new(
            "y",
            format!("has {} values, which is not n_samples × n_targets = {n} × {m}", y.len()),
        ));
    }
    require_finite("y", y)?;
    if !(alpha.is_finite() && alpha >= 0.0) {
        return Err(InvalidInput::new("alpha", format!("must be a finite number >= 0, got {alpha}")));
    }

    let x_mean = column_means(x, n, d);
    let y_mean = column_means(y, n, m);
    let xc = centred(x, n, d, &x_mean);
    let yc = centred(y, n, m, &y_mean);

    let cholesky = if d <= n {
        // Primal: (XcᵀXc + αI) W = XcᵀYc.
        let mut gram = Mat::<f64>::zeros(d, d);
        matmul(gram.as_mut(), Accum::Replace, xc.transpose(), xc.as_ref(), 1.0, Par::Seq);
        for i in 0..d {
            gram[(i, i)] += alpha;
        }
        let mut w = Mat::<f64>::zeros(d, m);
        matmul(w.as_mut(), Accum::Replace, xc.transpose(), yc.as_ref(), 1.0, Par::Seq);
        cholesky_solve(gram, &mut w).map(|()| w)
    } else {
        // Dual (kernel): W = Xcᵀ (XcXcᵀ + αI)⁻¹ Yc.
        let mut kernel = Mat::<f64>::zeros(n, n);
        matmul(kernel.as_mut(), Accum::Replace, xc.as_ref(), xc.transpose(), 1.0, Par::Seq);
        for i in 0..n {
            kernel[(i, i)] += alpha;
        }
        let mut dual = yc.clone();
        cholesky_solve(kernel, &mut dual).map(|()| {
            let mut w = Mat::<f64>::zeros(d, m);
            matmul(w.as_mut(), Accum::Replace, xc.transpose(), dual.as_ref(), 1.0, Par::Seq);
            w
        })
    };

    let (w, solver) = match cholesky {
        Some(w) => (w, RidgeSolver::Cholesky),
        None => (ridge_svd(xc.as_ref(), yc.as_ref(), alpha)?, RidgeSolver::Svd),
    };

    let coef = row_major(w.as_ref());
    let intercept = (0..m)
        .map(|j| {
            let mut acc = 0.0;
            for l in 0..d {
                acc += x_mean[l] * coef[l * m + j];
            }
            y_mean[j] - acc
        })
        .collect();
    Ok(Ridge { n_features: d, n_targets: m, coef, intercept, solver })
}

/// `W = V diag(s / (s² + α)) Uᵀ Yc` from the thin SVD of `Xc`, dropping `s <= max(n, d)·eps·s_max`.
fn ridge_svd(xc: MatRef<'_, f64>, yc: MatRef<'_, f64>, alpha: f64) -> Result<Mat<f64>> {
    let (n, d) = xc.shape();
    let m = yc.ncols();
    let (s, u, v) = thin_svd(xc, true, "x")?;
    let u = u.expect("U was requested");
    let r = s.len();
    let cutoff = (n.max(d) as f64) * f64::EPSILON * s.first().copied().unwrap_or(0.0);
    let mut t = Mat::<f64>::zeros(r, m);
    matmul(t.as_mut(), Accum::Replace, u.transpose(), yc, 1.0, Par::Seq);
    for (j, &sv) in s.iter().enumerate() {
        let factor = if sv > cutoff { sv / (sv * sv + alpha) } else { 0.0 };
        for c in 0..m {
            t[(j, c)] *= factor;
        }
    }
    let mut w = Mat::<f64>::zeros(d, m);
    matmul(w.as_mut(), Accum::Replace, v.as_ref(), t.as_ref(), 1.0, Par::Seq);
    Ok(w)
}

/// `x @ coef + intercept` for the row-major `n × d` matrix `x`, with `m = intercept.len()` and
/// `coef` row-major `d × m`; returns `n × m` row-major. Each entry is one sequential sum over the
/// `d` columns plus the intercept, so results do not depend on the batch, threads or CPU.
pub fn predict(x: &[f64], n: usize, coef: &[f64], intercept: &[f64]) -> Result<Vec<f64>> {
    let m = intercept.len();
    if m == 0 {
        return Err(InvalidInput::new("intercept", "is empty"));
    }
    require_finite("intercept", intercept)?;
    if coef.is_empty() || !coef.len().is_multiple_of(m) {
        return Err(InvalidInput::new(
            "coef",
            format!("has {} values, not a positive multiple of n_targets = {m}", coef.len()),
        ));
    }
    require_finite("coef", coef)?;
    let d = coef.len() / m;
    check_matrix("x", x, n, d)?;
    let mut out = vec![0.0; n * m];
    out.par_chunks_mut(m).zip(x.par_chunks(d)).for_each(|(dst, row)| {
        for (j, o) in dst.iter_mut().enumerate() {
            let mut acc = 0.0;
            for l in 0..d {
                acc += row[l] * coef[l * m + j];
            }
            *o = acc + intercept[j];
        }
    });
    Ok(out)
}

/// `ridge.predict(x, n)`.
pub fn ridge_predict(ridge: &Ridge, x: &[f64], n: usize) -> Result<Vec<f64>> {
    ridge.predict(x, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (SplitMix64 → uniform in [-1, 1)) for test data.
    struct Mix(u64);
    impl Mix {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
        fn matrix(&mut self, len: usize) -> Vec<f64> {
            (0..len).map(|_| self.next()).collect()
        }
    }

    /// `n × d` data with column scales `scales` (well separated spectrum) and an offset.
    fn scaled_data(n: usize, d: usize, seed: u64) -> Vec<f64> {
        let mut g = Mix(seed);
        let mut x = g.matrix(n * d);
        for row in x.chunks_exact_mut(d) {
            for (j, v) in row.iter_mut().enumerate() {
                *v = *v * (d - j) as f64 * 2.0 + 10.0 + j as f64;
            }
        }
        x
    }

    fn dot(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn pca_components_are_orthonormal_and_follow_the_sign_convention() {
        for (n, d, k) in [(50, 5, 5), (7, 12, 7), (40, 3, 2), (2, 1, 1)] {
            let x = scaled_data(n, d, 11);
            let p = pca_fit(&x, n, d, k).unwrap();
            assert_eq!((p.mean.len(), p.components.len(), p.explained_variance.len()), (d, k * d, k));
            for a in 0..k {
                let ca = &p.components[a * d..(a + 1) * d];
                for b in 0..k {
                    let cb = &p.components[b * d..(b + 1) * d];
                    let expected = if a == b { 1.0 } else { 0.0 };
                    assert!(close(dot(ca, cb), expected, 1e-12), "{n}x{d}: <c{a}, c{b}> = {}", dot(ca, cb));
                }
                let pivot =
                    ca.iter().enumerate().fold(0, |best, (l, v)| if v.abs() > ca[best].abs() { l } else { best });
                assert!(ca[pivot] > 0.0);
            }
            assert!(p.explained_variance.windows(2).all(|w| w[0] >= w[1]));
            assert!(p.explained_variance.iter().all(|&v| v >= 0.0));
        }
    }

    #[test]
    fn pca_variance_matches_the_projected_data() {
        let (n, d, k) = (200, 6, 4);
        let x = scaled_data(n, d, 3);
        let p = pca_fit(&x, n, d, k).unwrap();
        let z = p.transform(&x, n).unwrap();
        for j in 0..k {
            let col: Vec<f64> = (0..n).map(|i| z[i * k + j]).collect();
            let mean = col.iter().sum::<f64>() / n as f64;
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64;
            assert!(mean.abs() < 1e-10, "projected mean {mean}");
            assert!(close(var, p.explained_variance[j], 1e-11), "{var} vs {}", p.explained_variance[j]);
        }
        // The total variance is captured when k = d.
        let full = pca_fit(&x, n, d, d).unwrap();
        let total: f64 = (0..d)
            .map(|j| {
                let m = full.mean[j];
                (0..n).map(|i| (x[i * d + j] - m).powi(2)).sum::<f64>() / (n - 1) as f64
            })
            .sum();
        assert!(close(full.explained_variance.iter().sum(), total, 1e-12));
    }

    #[test]
    fn pca_of_a_known_diagonal_spectrum() {
        // Columns ±3, ±2, ±1 on disjoint rows: the covariance is diagonal, components are unit axes.
        let (n, d) = (6, 3);
        let mut x = vec![0.0; n * d];
        for (j, scale) in [3.0, 2.0, 1.0].into_iter().enumerate() {
            x[(2 * j) * d + j] = -scale;
            x[(2 * j + 1) * d + j] = scale;
        }
        let p = pca_fit(&x, n, d, 3).unwrap();
        for j in 0..3 {
            for l in 0..3 {
                let expected = if j == l { 1.0 } else { 0.0 };
                assert!(close(p.components[j * d + l], expected, 1e-14), "{:?}", p.components);
            }
        }
        for (v, scale) in p.explained_variance.iter().zip([3.0f64, 2.0, 1.0]) {
            assert!(close(*v, 2.0 * scale * scale / 5.0, 1e-14));
        }
    }

    #[test]
    fn fits_are_bit_identical_on_repeated_calls() {
        let (n, d) = (300, 9);
        let x = scaled_data(n, d, 5);
        let y = Mix(9).matrix(n * 2);
        let a = pca_fit(&x, n, d, 4).unwrap();
        let b = pca_fit(&x, n, d, 4).unwrap();
        assert_eq!(a, b);
        let ra = ridge_fit(&x, n, d, &y, 2, 0.5).unwrap();
        let rb = ridge_fit(&x, n, d, &y, 2, 0.5).unwrap();
        assert_eq!(ra, rb);
        let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.components), bits(&b.components));
        assert_eq!(bits(&ra.coef), bits(&rb.coef));
    }

    #[test]
    fn transform_is_row_independent() {
        let (n, d) = (64, 5);
        let x = scaled_data(n, d, 8);
        let p = pca_fit(&x, n, d, 3).unwrap();
        let all = p.transform(&x, n).unwrap();
        for i in 0..n {
            let one = p.transform(&x[i * d..(i + 1) * d], 1).unwrap();
            assert_eq!(one, all[i * 3..(i + 1) * 3]);
        }
    }

    /// Residual of the ridge normal equations, `(XcᵀXc + αI) W - XcᵀYc`, relative to its scale.
    fn normal_equation_residual(x: &[f64], n: usize, d: usize, y: &[f64], m: usize, alpha: f64, r: &Ridge) -> f64 {
        let xm = column_means(x, n, d);
        let ym = column_means(y, n, m);
        let mut worst: f64 = 0.0;
        for a in 0..d {
            for j in 0..m {
                let mut lhs = alpha * r.coef[a * m + j];
                let mut rhs = 0.0;
                let mut scale = alpha * r.coef[a * m + j].abs();
                for i in 0..n {
                    let xa = x[i * d + a] - xm[a];
                    let pred: f64 = (0..d).map(|b| (x[i * d + b] - xm[b]) * r.coef[b * m + j]).sum();
                    lhs += xa * pred;
                    rhs += xa * (y[i * m + j] - ym[j]);
                    scale += (xa * pred).abs() + (xa * (y[i * m + j] - ym[j])).abs();
                }
                worst = worst.max((lhs - rhs).abs() / (scale + f64::MIN_POSITIVE));
            }
        }
        worst
    }

    #[test]
    fn ridge_solves_the_penalized_normal_equations() {
        for (n, d, m, alpha) in [(100, 4, 1, 0.0), (100, 4, 3, 2.5), (10, 30, 2, 0.7), (5, 5, 1, 1e-3)] {
            let x = scaled_data(n, d, 21);
            let y = Mix(4).matrix(n * m);
            let r = ridge_fit(&x, n, d, &y, m, alpha).unwrap();
            assert_eq!(r.solver, RidgeSolver::Cholesky, "{n}x{d} alpha {alpha}");
            let res = normal_equation_residual(&x, n, d, &y, m, alpha, &r);
            assert!(res < 1e-11, "{n}x{d}x{m} alpha {alpha}: residual {res}");
            // The intercept makes the mean prediction equal the mean target.
            let pred = r.predict(&x, n).unwrap();
            for j in 0..m {
                let pm = (0..n).map(|i| pred[i * m + j]).sum::<f64>() / n as f64;
                let ym = (0..n).map(|i| y[i * m + j]).sum::<f64>() / n as f64;
                assert!(close(pm, ym, 1e-12));
            }
        }
    }

    #[test]
    fn ridge_recovers_an_exact_linear_model() {
        let (n, d) = (40, 3);
        let x = scaled_data(n, d, 2);
        let w = [1.5, -2.0, 0.25];
        let y: Vec<f64> = x.chunks_exact(d).map(|r| dot(r, &w) + 7.0).collect();
        let r = ridge_fit(&x, n, d, &y, 1, 0.0).unwrap();
        for (c, e) in r.coef.iter().zip(w) {
            assert!(close(*c, e, 1e-12), "{:?}", r.coef);
        }
        assert!(close(r.intercept[0], 7.0, 1e-11), "{:?}", r.intercept);
    }

    #[test]
    fn ridge_falls_back_to_the_svd_for_collinear_columns() {
        // Column 2 = column 0 + column 1: XcᵀXc is singular at alpha = 0.
        let (n, d) = (30, 3);
        let base = Mix(6).matrix(n * 2);
        let x: Vec<f64> = base.chunks_exact(2).flat_map(|r| [r[0], r[1], r[0] + r[1]]).collect();
        let y: Vec<f64> = base.chunks_exact(2).map(|r| 2.0 * r[0] - r[1] + 0.5).collect();
        let r = ridge_fit(&x, n, d, &y, 1, 0.0).unwrap();
        assert_eq!(r.solver, RidgeSolver::Svd);
        // The minimum-norm solution of [a, b, a + b] w = 2a - b is w = (5, -4, 1) / 3.
        for (c, e) in r.coef.iter().zip([5.0 / 3.0, -4.0 / 3.0, 1.0 / 3.0]) {
            assert!(close(*c, e, 1e-10), "{:?}", r.coef);
        }
        assert!(close(r.intercept[0], 0.5, 1e-10));
        // Constant inputs at alpha = 0: nothing to fit, the intercept is the mean target.
        let r = ridge_fit(&vec![3.0; n * 2], n, 2, &y, 1, 0.0).unwrap();
        assert_eq!(r.coef, vec![0.0, 0.0]);
        assert!(close(r.intercept[0], y.iter().sum::<f64>() / n as f64, 1e-14));
    }

    #[test]
    fn bad_inputs_name_the_argument() {
        let x = scaled_data(10, 3, 1);
        let err = |r: Result<Pca>| r.unwrap_err().argument;
        assert_eq!(err(pca_fit(&x, 10, 3, 0)), "k");
        assert_eq!(err(pca_fit(&x, 10, 3, 4)), "k");
        assert_eq!(err(pca_fit(&x[..3], 1, 3, 1)), "x");
        assert_eq!(err(pca_fit(&x, 10, 4, 1)), "x");
        let mut bad = x.clone();
        bad[4] = f64::NAN;
        let e = pca_fit(&bad, 10, 3, 1).unwrap_err();
        assert_eq!(e.to_string(), "x: contains a non-finite value (NaN) at flat index 4");
        let rerr = |r: Result<Ridge>| r.unwrap_err().argument;
        let y = vec![0.0; 10];
        assert_eq!(rerr(ridge_fit(&x, 10, 3, &y, 1, -1.0)), "alpha");
        assert_eq!(rerr(ridge_fit(&x, 10, 3, &y, 1, f64::NAN)), "alpha");
        assert_eq!(rerr(ridge_fit(&x, 10, 3, &y[..9], 1, 1.0)), "y");
        assert_eq!(rerr(ridge_fit(&x, 10, 3, &bad[..10], 1, 1.0)), "y");
        assert_eq!(rerr(ridge_fit(&[], 0, 3, &[], 1, 1.0)), "x");
        let p = pca_fit(&x, 10, 3, 2).unwrap();
        assert_eq!(project(&x[..4], 1, &p.mean, &p.components).unwrap_err().argument, "x");
        assert_eq!(project(&x, 10, &p.mean, &p.components[..5]).unwrap_err().argument, "components");
        assert_eq!(project(&x, 10, &[], &p.components).unwrap_err().argument, "mean");
        assert_eq!(predict(&x, 10, &[1.0, 2.0], &[0.0]).unwrap_err().argument, "x");
        assert_eq!(predict(&x, 10, &[1.0; 3], &[]).unwrap_err().argument, "intercept");
        assert_eq!(predict(&x, 10, &[1.0; 3], &[0.0, 1.0]).unwrap_err().argument, "coef");
    }
}
