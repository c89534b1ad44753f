//! Dense linear-algebra kernels for the Riccati-like backward pass of iLQR and DDP.
//!
//! Everything here writes into caller-provided, preallocated storage (faer [`MatMut`] views), so
//! the solvers' iteration loops never allocate. The kernels are:
//!
//! * [`RegularizedCholesky`]: the factorization `L Lᵀ = Q_uu + λ I` that *reports* a
//!   non-positive-definite matrix (with the failing pivot) instead of failing, which is exactly the
//!   signal "raise λ and retry" of the Levenberg–Marquardt schedule;
//! * [`RegularizedCholesky::solve_in_place`]: one factorization, many right-hand sides, so the
//!   feed-forward gain `k = −(Q_uu + λI)⁻¹ Q_u` and the feedback gain `K = −(Q_uu + λI)⁻¹ Q_ux`
//!   come from a single factorization (`[k K] = −(Q_uu + λI)⁻¹ [Q_u Q_ux]`);
//! * [`sandwich`]: the congruence products `Aᵀ P B` with a caller-provided scratch;
//! * [`gemm`], [`gemv`], [`gemv_t`], [`symmetrize`]: thin wrappers with explicit accumulation;
//! * [`copy`], [`add_to`], [`copy_transpose`]: block copies and adds by column slices, and
//!   the column-major transposes the backward pass keeps of `f_x`, `f_u` and `K` (a transposed
//!   left operand makes faer's small-matrix kernels copy it at every product);
//! * [`BoxQp`]: box-constrained QPs by projected Newton for control-limited DDP.
//!
//! The crate re-exports the faer types it speaks in ([`Mat`], [`MatRef`], [`MatMut`],
//! [`ColMut`]).
#![warn(missing_docs)]

pub use faer::{Accum, ColMut, Mat, MatMut, MatRef, Par, Scale};

mod boxqp;
pub use boxqp::{valid_bound_pair, BoxQp, BoxQpStatus};

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;

/// Errors of the linear-algebra layer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinalgError {
    /// The matrix handed to the Cholesky factorization is not (numerically) positive definite.
    #[error("matrix of size {dim} is not positive definite: pivot {pivot} is not positive")]
    NotPositiveDefinite {
        /// Dimension of the matrix.
        dim: usize,
        /// Index of the first pivot that was ≤ 0 (or not finite).
        pivot: usize,
    },
    /// Operands have incompatible shapes.
    #[error("dimension mismatch in {op}: expected {expected}, got {got}")]
    Dimension {
        /// The operation that was called.
        op: &'static str,
        /// What was expected, e.g. "3x3".
        expected: String,
        /// What was passed.
        got: String,
    },
}

/// Cholesky factorization `L Lᵀ = A + λ I` of a symmetric matrix with a diagonal shift λ,
/// held in preallocated storage of a fixed dimension.
///
/// Only the lower triangle of `A` is read. [`factor`](Self::factor) returns
/// [`LinalgError::NotPositiveDefinite`] when a pivot is not positive (or the matrix contains a
/// non-finite number), leaving the factor invalid until the next successful call.
pub struct RegularizedCholesky {
    l: Mat<f64>,
    buf: MemBuffer,
    valid: bool,
}

impl std::fmt::Debug for RegularizedCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RegularizedCholesky")
            .field("dim", &self.dim())
            .field("valid", &self.valid)
            .finish()
    }
}

impl RegularizedCholesky {
    /// Workspace for matrices of dimension `dim`. Allocates once.
    pub fn new(dim: usize) -> Self {
        let req = Self::scratch(dim);
        Self {
            l: Mat::zeros(dim, dim),
            buf: MemBuffer::new(req),
            valid: false,
        }
    }

    /// faer's scratch for factoring a `dim × dim` matrix and solving with `dim + 1` columns.
    fn scratch(dim: usize) -> StackReq {
        llt::factor::cholesky_in_place_scratch::<f64>(dim, Par::Seq, Default::default()).or(
            llt::solve::solve_in_place_scratch::<f64>(dim, dim + 1, Par::Seq),
        )
    }

    /// The heap bytes [`new`](Self::new) allocates for `dim`: the factor ([`mat_bytes`]) and
    /// faer's scratch buffer.
    pub fn workspace_bytes(dim: usize) -> u64 {
        mat_bytes(dim, dim).saturating_add(Self::scratch(dim).size_bytes() as u64)
    }

    /// Dimension of the matrices this workspace factors.
    pub fn dim(&self) -> usize {
        self.l.nrows()
    }

    /// Factor `A + shift·I`. `a` must be `dim × dim`; only its lower triangle is read.
    pub fn factor(&mut self, a: MatRef<'_, f64>, shift: f64) -> Result<(), LinalgError> {
        let n = self.dim();
        if a.nrows() != n || a.ncols() != n {
            return Err(LinalgError::Dimension {
                op: "RegularizedCholesky::factor",
                expected: format!("{n}x{n}"),
                got: format!("{}x{}", a.nrows(), a.ncols()),
            });
        }
        self.valid = false;
        // The first row of the lower triangle with a non-finite entry: its pivot is the first
        // that a non-finite number reaches (entry (i, j), j ≤ i, enters pivots i and later).
        let mut bad_row = n;
        for j in 0..n {
            for i in j..n {
                let v = a[(i, j)] + if i == j { shift } else { 0.0 };
                if !v.is_finite() {
                    bad_row = bad_row.min(i);
                }
                self.l[(i, j)] = v;
            }
        }
        let stack = MemStack::new(&mut self.buf);
        if bad_row < n {
            // The leading block before that row is finite: a pivot ≤ 0 in it comes first.
            let lead = self.l.as_mut().submatrix_mut(0, 0, bad_row, bad_row);
            let pivot = match llt::factor::cholesky_in_place(
                lead,
                Default::default(),
                Par::Seq,
                stack,
                Default::default(),
            ) {
                Err(llt::factor::LltError::NonPositivePivot { index }) => index,
                Ok(_) => (0..bad_row)
                    .find(|&j| !(self.l[(j, j)].is_finite() && self.l[(j, j)] > 0.0))
                    .unwrap_or(bad_row),
            };
            return Err(LinalgError::NotPositiveDefinite { dim: n, pivot });
        }
        match llt::factor::cholesky_in_place(
            self.l.as_mut(),
            Default::default(),
            Par::Seq,
            stack,
            Default::default(),
        ) {
            Ok(_) => {
                // faer rejects pivots ≤ 0; a non-finite diagonal of L (from an overflow) is
                // rejected here too. A positive pivot, however tiny, is accepted.
                for j in 0..n {
                    let d = self.l[(j, j)];
                    if !(d.is_finite() && d > 0.0) {
                        return Err(LinalgError::NotPositiveDefinite { dim: n, pivot: j });
                    }
                }
                self.valid = true;
                Ok(())
            }
            Err(llt::factor::LltError::NonPositivePivot { index }) => {
                Err(LinalgError::NotPositiveDefinite {
                    dim: n,
                    pivot: index,
                })
            }
        }
    }

    /// Whether the last [`factor`](Self::factor) succeeded.
    pub fn is_valid(&self) -> bool {
        self.valid
    }

    /// The lower-triangular factor `L` (its strict upper triangle is unspecified).
    pub fn factor_l(&self) -> MatRef<'_, f64> {
        self.l.as_ref()
    }

    /// Overwrite `rhs` (dim × m) with `(A + λI)⁻¹ rhs`, using the last factorization.
    ///
    /// # Panics
    /// If no factorization succeeded before (an internal invariant of the solvers, which only
    /// solve after a successful factorization) or the row count differs from `dim`.
    pub fn solve_in_place(&mut self, rhs: MatMut<'_, f64>) {
        assert!(
            self.valid,
            "solve_in_place called without a valid factorization"
        );
        assert_eq!(
            rhs.nrows(),
            self.dim(),
            "right-hand side has the wrong row count"
        );
        let stack = MemStack::new(&mut self.buf);
        llt::solve::solve_in_place(self.l.as_ref(), rhs, Par::Seq, stack);
    }
}

/// The rows an owned `Mat<f64>` of `rows` rows stores per column: faer starts every column on
/// a 64-byte boundary, so a column of `r` rows takes `⌈r/8⌉·8` values (`col_stride()`; tested
/// against faer). For memory estimates (`ddpkit_ocp::workspace_bytes`).
pub fn stored_rows(rows: usize) -> usize {
    rows.div_ceil(8).saturating_mul(8)
}

/// The heap bytes an owned `Mat<f64>` of `rows × cols` requests: `8·p(rows)·cols` with
/// `p` = [`stored_rows`], 0 when either size is 0 (no allocation). For memory estimates.
pub fn mat_bytes(rows: usize, cols: usize) -> u64 {
    if rows == 0 || cols == 0 {
        0
    } else {
        (stored_rows(rows) as u64)
            .saturating_mul(cols as u64)
            .saturating_mul(8)
    }
}

/// Products with at most this many multiply-adds (`m·n·k`) use the small fixed-loop kernel
/// [`gemm_small`]; larger ones go to faer. Chosen from `benches/linalg.rs` (see
/// `docs/benchmarks.md`): below it faer's dispatch overhead dominates.
pub const SMALL_GEMM_FLOPS: usize = 64;

/// `dst = beta·dst + alpha · lhs · rhs`, where `accum` chooses whether `dst` is replaced
/// (`Accum::Replace`, beta = 0) or accumulated into (`Accum::Add`, beta = 1).
///
/// Tiny products (the pendulum's 2×2 blocks) use [`gemm_small`]; from about 4×4×4 on faer's
/// `matmul` (nano-gemm kernels) is faster — 74 ns against 312 ns at 7×7×14, 265 ns against
/// 1.1 µs at 14×14×14 (`benches/linalg.rs`).
#[inline]
pub fn gemm(
    dst: MatMut<'_, f64>,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    alpha: f64,
) {
    if dst.nrows() * dst.ncols() * lhs.ncols() <= SMALL_GEMM_FLOPS {
        gemm_small(dst, accum, lhs, rhs, alpha);
    } else {
        gemm_faer(dst, accum, lhs, rhs, alpha);
    }
}

/// [`gemm`] through faer's `matmul`, whatever the size.
#[inline]
pub fn gemm_faer(
    dst: MatMut<'_, f64>,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    alpha: f64,
) {
    faer::linalg::matmul::matmul(dst, accum, lhs, rhs, alpha, Par::Seq);
}

/// [`gemm`] by plain loops over strided views (no dispatch, no packing): the kernel for small
/// blocks. `dst(i, j) = beta·dst(i, j) + alpha · Σ_p lhs(i, p)·rhs(p, j)`.
///
/// # Panics
/// If the shapes do not conform.
#[inline]
pub fn gemm_small(
    dst: MatMut<'_, f64>,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    alpha: f64,
) {
    let (m, n, k) = (dst.nrows(), dst.ncols(), lhs.ncols());
    assert!(
        lhs.nrows() == m && rhs.nrows() == k && rhs.ncols() == n,
        "gemm_small: shapes do not conform"
    );
    let add = matches!(accum, Accum::Add);
    let (lp, lrs, lcs) = (lhs.as_ptr(), lhs.row_stride(), lhs.col_stride());
    let (rp, rrs, rcs) = (rhs.as_ptr(), rhs.row_stride(), rhs.col_stride());
    let (dp, drs, dcs) = (dst.as_ptr_mut(), dst.row_stride(), dst.col_stride());
    for j in 0..n {
        for i in 0..m {
            let mut s = 0.0;
            for p in 0..k {
                // SAFETY: i < m, p < k, j < n are within the views' shapes checked above, and
                // the strides are the views' own.
                unsafe {
                    s += *lp.offset(i as isize * lrs + p as isize * lcs)
                        * *rp.offset(p as isize * rrs + j as isize * rcs);
                }
            }
            // SAFETY: (i, j) is inside `dst`.
            unsafe {
                let d = dp.offset(i as isize * drs + j as isize * dcs);
                *d = if add { *d + alpha * s } else { alpha * s };
            }
        }
    }
}

/// `y (+)= alpha · Aᵀ x` for a column vector `x` given as a slice (a thin `gemm`).
#[inline]
pub fn gemv_t(y: &mut [f64], accum: Accum, a: MatRef<'_, f64>, x: &[f64], alpha: f64) {
    gemv(y, accum, a.transpose(), x, alpha);
}

/// `y (+)= alpha · A x` for a column vector `x` given as a slice.
#[inline]
pub fn gemv(y: &mut [f64], accum: Accum, a: MatRef<'_, f64>, x: &[f64], alpha: f64) {
    let n = y.len();
    let xm = MatRef::from_column_major_slice(x, x.len(), 1);
    let ym = MatMut::from_column_major_slice_mut(y, n, 1);
    gemm(ym, accum, a, xm, alpha);
}

/// The congruence product `dst (+)= Aᵀ P B`, computed as `tmp = P B`, `dst (+)= Aᵀ tmp`.
///
/// Shapes: `A` is r × m, `P` is r × r, `B` is r × n, `tmp` is r × n and `dst` is m × n. The
/// solvers' backward pass forms the same products (`f_xᵀ V_xx f_x`, `f_uᵀ V_xx f_u`,
/// `f_uᵀ V_xx f_x`) from `Aᵀ` stored column-major ([`copy_transpose`]) instead, because the
/// transposed left operand here is copied by faer's small-matrix kernels at every call.
#[inline]
pub fn sandwich(
    dst: MatMut<'_, f64>,
    accum: Accum,
    a: MatRef<'_, f64>,
    p: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    tmp: MatMut<'_, f64>,
) {
    sandwich_pretransposed(dst, accum, a.transpose(), p, b, tmp);
}

/// [`sandwich`] with the left factor given as its transpose, `at = Aᵀ` (m × r), stored
/// column-major: `tmp = P B`, `dst (+)= at · tmp`. The backward pass's form of `f_xᵀ V_xx' f_x`
/// and `f_uᵀ V_xx' f_u`, with `f_xᵀ`, `f_uᵀ` kept by [`copy_transpose`]: a column-major left
/// operand goes straight to faer's kernels, a transposed one is copied at every product.
#[inline]
pub fn sandwich_pretransposed(
    dst: MatMut<'_, f64>,
    accum: Accum,
    at: MatRef<'_, f64>,
    p: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    mut tmp: MatMut<'_, f64>,
) {
    gemm(tmp.as_mut(), Accum::Replace, p, b, 1.0);
    gemm(dst, accum, at, tmp.as_ref(), 1.0);
}

/// Replace a square matrix by its symmetric part, `A ← (A + Aᵀ)/2`.
///
/// # Panics
/// If `a` is not square (as the other operations of this module panic on mismatched shapes).
pub fn symmetrize(mut a: MatMut<'_, f64>) {
    let n = a.nrows();
    assert_eq!(
        n,
        a.ncols(),
        "symmetrize: a {n}x{} matrix is not square",
        a.ncols()
    );
    for j in 0..n {
        for i in (j + 1)..n {
            let s = 0.5 * (a[(i, j)] + a[(j, i)]);
            a[(i, j)] = s;
            a[(j, i)] = s;
        }
    }
}

/// `dst = src` (equal shapes). When both are column-major (unit row stride, as every matrix the
/// solvers own), column by column as slice copies; otherwise faer's `copy_from`, which at the
/// backward pass's sizes goes element by element through its generic zip (measured: about five
/// instructions per element against under one).
///
/// # Panics
/// If the shapes differ.
#[inline]
pub fn copy(mut dst: MatMut<'_, f64>, src: MatRef<'_, f64>) {
    let (m, n) = (dst.nrows(), dst.ncols());
    assert!(
        src.nrows() == m && src.ncols() == n,
        "copy: shapes differ ({m}x{n} and {}x{})",
        src.nrows(),
        src.ncols()
    );
    if dst.row_stride() == 1 && src.row_stride() == 1 {
        for j in 0..n {
            let d = dst.as_mut().col_mut(j).try_as_col_major_mut();
            let s = src.col(j).try_as_col_major();
            match (d, s) {
                (Some(d), Some(s)) => d.as_slice_mut().copy_from_slice(s.as_slice()),
                // Unreachable after the stride check; kept total rather than silent.
                _ => dst.as_mut().col_mut(j).copy_from(src.col(j)),
            }
        }
    } else {
        dst.copy_from(src);
    }
}

/// `dst += src` (equal shapes), like [`copy`]: column by column over contiguous slices when both
/// are column-major, else faer's element-wise `+=`.
///
/// The body parallels [`copy`]'s on purpose: one shared body taking the per-column operation as
/// a closure was measured at 0.5 % more instructions per iLQR iteration (docs/benchmarks.md).
///
/// # Panics
/// If the shapes differ.
#[inline]
pub fn add_to(mut dst: MatMut<'_, f64>, src: MatRef<'_, f64>) {
    let (m, n) = (dst.nrows(), dst.ncols());
    assert!(
        src.nrows() == m && src.ncols() == n,
        "add_to: shapes differ ({m}x{n} and {}x{})",
        src.nrows(),
        src.ncols()
    );
    if dst.row_stride() == 1 && src.row_stride() == 1 {
        for j in 0..n {
            let d = dst.as_mut().col_mut(j).try_as_col_major_mut();
            let s = src.col(j).try_as_col_major();
            match (d, s) {
                (Some(d), Some(s)) => {
                    for (x, y) in d.as_slice_mut().iter_mut().zip(s.as_slice()) {
                        *x += *y;
                    }
                }
                // Unreachable after the stride check; kept total rather than silent.
                _ => {
                    let mut d = dst.as_mut().col_mut(j);
                    d += src.col(j);
                }
            }
        }
    } else {
        dst += src;
    }
}

/// `dst = srcᵀ` (`dst` m × n, `src` n × m), by plain loops over the views' strides. The solvers
/// keep `f_xᵀ`, `f_uᵀ` and `Kᵀ` column-major this way, because a transposed (row-major) left
/// operand makes faer's small-matrix kernels copy it at every product.
///
/// # Panics
/// If the shapes do not conform.
#[inline]
pub fn copy_transpose(mut dst: MatMut<'_, f64>, src: MatRef<'_, f64>) {
    let (m, n) = (dst.nrows(), dst.ncols());
    assert!(
        src.nrows() == n && src.ncols() == m,
        "copy_transpose: shapes do not conform ({m}x{n} and {}x{})",
        src.nrows(),
        src.ncols()
    );
    let (sp, srs, scs) = (src.as_ptr(), src.row_stride(), src.col_stride());
    let (dp, drs, dcs) = (
        dst.as_mut().as_ptr_mut(),
        dst.row_stride(),
        dst.col_stride(),
    );
    for i in 0..m {
        for j in 0..n {
            // SAFETY: i < m = src.ncols() = dst.nrows() and j < n = src.nrows() = dst.ncols(),
            // checked above; the strides are the views' own.
            unsafe {
                *dp.offset(i as isize * drs + j as isize * dcs) =
                    *sp.offset(j as isize * srs + i as isize * scs);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `stored_rows` is faer's column stride of an owned matrix, for sizes around the padding's
    /// steps.
    #[test]
    fn stored_rows_is_faers_column_stride() {
        for rows in [1, 2, 7, 8, 9, 14, 15, 16, 17, 21, 24, 25, 33, 64, 100] {
            for cols in [1, 3, 14] {
                let m = Mat::<f64>::zeros(rows, cols);
                assert_eq!(m.col_stride(), stored_rows(rows) as isize, "{rows}×{cols}");
            }
        }
    }

    /// `copy` and `copy_transpose` equal faer's element-wise copies bitwise, on owned
    /// (column-major) matrices and on strided and transposed views.
    #[test]
    fn copies_match_faer() {
        let a = Mat::from_fn(9, 5, |i, j| (i * 31 + j * 17) as f64 / 7.0 - 3.0);
        let mut d = Mat::zeros(9, 5);
        copy(d.as_mut(), a.as_ref());
        assert_eq!(d, a);
        // Sub-view with a non-trivial column stride, and a transposed (row-major) source.
        let mut d2 = Mat::zeros(4, 3);
        copy(d2.as_mut(), a.as_ref().submatrix(2, 1, 4, 3));
        assert_eq!(d2, a.as_ref().submatrix(2, 1, 4, 3).to_owned());
        let mut d3 = Mat::zeros(5, 9);
        copy(d3.as_mut(), a.transpose());
        assert_eq!(d3, a.transpose().to_owned());
        let mut t = Mat::zeros(5, 9);
        copy_transpose(t.as_mut(), a.as_ref());
        assert_eq!(t, a.transpose().to_owned());
        let mut t2 = Mat::zeros(3, 4);
        copy_transpose(t2.as_mut(), a.as_ref().submatrix(2, 1, 4, 3));
        assert_eq!(t2, a.as_ref().submatrix(2, 1, 4, 3).transpose().to_owned());
        // Transposed (row-major) source of copy_transpose: the result is the matrix itself.
        let mut t3 = Mat::zeros(9, 5);
        copy_transpose(t3.as_mut(), a.transpose());
        assert_eq!(t3, a);
        // Strided and transposed destinations.
        let mut big = Mat::zeros(12, 8);
        copy(big.as_mut().submatrix_mut(1, 2, 9, 5), a.as_ref());
        assert_eq!(big.as_ref().submatrix(1, 2, 9, 5).to_owned(), a);
        let mut big_t = Mat::zeros(8, 12);
        copy(
            big_t.as_mut().transpose_mut().submatrix_mut(1, 2, 9, 5),
            a.as_ref(),
        );
        assert_eq!(
            big_t.as_ref().transpose().submatrix(1, 2, 9, 5).to_owned(),
            a
        );
        let mut dt = Mat::zeros(9, 5);
        copy_transpose(dt.as_mut().transpose_mut(), a.as_ref());
        assert_eq!(dt, a);
        let mut dt2 = Mat::zeros(12, 8);
        copy_transpose(
            dt2.as_mut().submatrix_mut(2, 1, 5, 4),
            a.as_ref().submatrix(3, 0, 4, 5),
        );
        assert_eq!(
            dt2.as_ref().submatrix(2, 1, 5, 4).to_owned(),
            a.as_ref().submatrix(3, 0, 4, 5).transpose().to_owned()
        );
    }

    /// `add_to` equals faer's `+=` bitwise on owned, strided and transposed operands.
    #[test]
    fn add_to_matches_faer() {
        let a = Mat::from_fn(9, 5, |i, j| (i * 31 + j * 17) as f64 / 7.0 - 3.0);
        let b = Mat::from_fn(9, 5, |i, j| ((i * 5 + j * 3) % 7) as f64 / 3.0 - 1.0);
        let mut d = b.clone();
        add_to(d.as_mut(), a.as_ref());
        let mut e = b.clone();
        e += a.as_ref();
        assert_eq!(d, e);
        assert_eq!(d[(4, 3)], b[(4, 3)] + a[(4, 3)]);
        // Strided source and destination, transposed source, transposed destination.
        let mut big = Mat::from_fn(12, 8, |i, j| (i + 2 * j) as f64);
        let mut big_e = big.clone();
        add_to(
            big.as_mut().submatrix_mut(1, 2, 4, 3),
            a.as_ref().submatrix(2, 1, 4, 3),
        );
        let mut v = big_e.as_mut().submatrix_mut(1, 2, 4, 3);
        v += a.as_ref().submatrix(2, 1, 4, 3);
        assert_eq!(big, big_e);
        let mut t = Mat::from_fn(5, 9, |i, j| (i * j) as f64);
        let mut t_e = t.clone();
        add_to(t.as_mut(), a.transpose());
        t_e += a.transpose();
        assert_eq!(t, t_e);
        let mut dt = b.clone();
        add_to(dt.as_mut().transpose_mut(), a.transpose());
        assert_eq!(dt, e);
    }

    #[test]
    #[should_panic(expected = "add_to: shapes differ")]
    fn add_to_checks_shapes() {
        let a = Mat::<f64>::zeros(3, 2);
        let mut d = Mat::zeros(2, 3);
        add_to(d.as_mut(), a.as_ref());
    }

    #[test]
    #[should_panic(expected = "copy: shapes differ")]
    fn copy_checks_shapes() {
        let a = Mat::<f64>::zeros(3, 2);
        let mut d = Mat::zeros(2, 3);
        copy(d.as_mut(), a.as_ref());
    }

    #[test]
    #[should_panic(expected = "copy_transpose: shapes do not conform")]
    fn copy_transpose_checks_shapes() {
        let a = Mat::<f64>::zeros(3, 2);
        let mut d = Mat::zeros(3, 2);
        copy_transpose(d.as_mut(), a.as_ref());
    }

    fn spd(n: usize) -> Mat<f64> {
        // A = B Bᵀ + n I with a fixed pseudo-random B.
        let b = Mat::from_fn(n, n, |i, j| ((i * 7 + j * 13) % 11) as f64 / 11.0 - 0.4);
        let mut a = Mat::zeros(n, n);
        gemm(a.as_mut(), Accum::Replace, b.as_ref(), b.transpose(), 1.0);
        for i in 0..n {
            a[(i, i)] += n as f64;
        }
        a
    }

    #[test]
    fn cholesky_solves_to_machine_precision() {
        for n in [1, 2, 7, 14] {
            let a = spd(n);
            let mut ch = RegularizedCholesky::new(n);
            ch.factor(a.as_ref(), 0.5).unwrap();
            let x_true = Mat::from_fn(n, 3, |i, j| (i + 2 * j) as f64 - 1.5);
            let mut shifted = a.clone();
            for i in 0..n {
                shifted[(i, i)] += 0.5;
            }
            let mut rhs = Mat::zeros(n, 3);
            gemm(
                rhs.as_mut(),
                Accum::Replace,
                shifted.as_ref(),
                x_true.as_ref(),
                1.0,
            );
            ch.solve_in_place(rhs.as_mut());
            for j in 0..3 {
                for i in 0..n {
                    assert!((rhs[(i, j)] - x_true[(i, j)]).abs() < 1e-12);
                }
            }
        }
    }

    /// The reported pivot is the first one the factorization cannot take: a non-finite entry
    /// (i, j) of the lower triangle reaches pivot i first (not j), and a pivot ≤ 0 before row
    /// i comes before it.
    #[test]
    fn the_first_failing_pivot_is_reported() {
        let pivot = |a: &Mat<f64>| match RegularizedCholesky::new(a.nrows()).factor(a.as_ref(), 0.0)
        {
            Err(LinalgError::NotPositiveDefinite { pivot, .. }) => pivot,
            other => panic!("{other:?}"),
        };
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut a = spd(5);
            a[(3, 0)] = bad;
            assert_eq!(pivot(&a), 3);
            a[(2, 1)] = bad;
            assert_eq!(pivot(&a), 2);
            // A non-positive pivot in the finite leading block comes first.
            a[(1, 1)] = -1.0;
            assert_eq!(pivot(&a), 1);
            // A non-finite diagonal entry: its own pivot.
            let mut d = spd(5);
            d[(4, 4)] = bad;
            assert_eq!(pivot(&d), 4);
            d[(0, 0)] = bad;
            assert_eq!(pivot(&d), 0);
        }
        // Without non-finite entries, faer's pivot: the 3rd diagonal made negative.
        let mut a = spd(5);
        a[(2, 2)] = -1e3;
        assert_eq!(pivot(&a), 2);
    }

    #[test]
    fn indefinite_is_reported_not_panicked() {
        let mut a = spd(4);
        a[(2, 2)] = -100.0;
        let mut ch = RegularizedCholesky::new(4);
        let err = ch.factor(a.as_ref(), 0.0).unwrap_err();
        assert!(matches!(
            err,
            LinalgError::NotPositiveDefinite { dim: 4, .. }
        ));
        assert!(!ch.is_valid());
        // A large enough shift makes it positive definite again.
        ch.factor(a.as_ref(), 200.0).unwrap();
        let mut nan = spd(3);
        nan[(1, 0)] = f64::NAN;
        let mut ch3 = RegularizedCholesky::new(3);
        assert!(matches!(
            ch3.factor(nan.as_ref(), 0.0),
            Err(LinalgError::NotPositiveDefinite { dim: 3, pivot: 1 })
        ));
        assert!(matches!(
            ch3.factor(a.as_ref(), 0.0),
            Err(LinalgError::Dimension { .. })
        ));
    }

    #[test]
    fn sandwich_matches_explicit_product() {
        let a = Mat::from_fn(4, 3, |i, j| (i as f64 - j as f64) * 0.3 + 0.1);
        let b = Mat::from_fn(4, 2, |i, j| (i * j) as f64 * 0.2 - 0.5);
        let p = spd(4);
        let mut tmp = Mat::zeros(4, 2);
        let mut out = Mat::from_fn(3, 2, |_, _| 1.0);
        sandwich(
            out.as_mut(),
            Accum::Add,
            a.as_ref(),
            p.as_ref(),
            b.as_ref(),
            tmp.as_mut(),
        );
        for i in 0..3 {
            for j in 0..2 {
                let mut s = 1.0;
                for r in 0..4 {
                    for c in 0..4 {
                        s += a[(r, i)] * p[(r, c)] * b[(c, j)];
                    }
                }
                assert!((out[(i, j)] - s).abs() < 1e-12);
            }
        }
        // The pre-transposed form gives the same numbers, bitwise (the same two products).
        let mut at = Mat::zeros(3, 4);
        copy_transpose(at.as_mut(), a.as_ref());
        let mut out2 = Mat::from_fn(3, 2, |_, _| 1.0);
        sandwich_pretransposed(
            out2.as_mut(),
            Accum::Add,
            at.as_ref(),
            p.as_ref(),
            b.as_ref(),
            tmp.as_mut(),
        );
        assert_eq!(out2, out);
    }

    #[test]
    fn gemv_variants() {
        let a = Mat::from_fn(3, 2, |i, j| (i + 3 * j) as f64);
        let x = [1.0, -2.0, 0.5];
        let mut y = [1.0, 1.0];
        gemv_t(&mut y, Accum::Add, a.as_ref(), &x, 2.0);
        assert_eq!(
            y,
            [1.0 + 2.0 * (0.0 - 2.0 + 1.0), 1.0 + 2.0 * (3.0 - 8.0 + 2.5)]
        );
        let mut z = [0.0; 3];
        gemv(&mut z, Accum::Replace, a.as_ref(), &[1.0, 1.0], 1.0);
        assert_eq!(z, [3.0, 5.0, 7.0]);
        let mut s = Mat::from_fn(2, 2, |i, j| (i * 2 + j) as f64);
        symmetrize(s.as_mut());
        assert_eq!(s[(0, 1)], 1.5);
        assert_eq!(s[(1, 0)], 1.5);
    }
}
