//! Box-constrained quadratic programs by projected Newton, for control-limited DDP
//! (Tassa, Mansard & Todorov, "Control-limited differential dynamic programming", ICRA 2014).
//!
//! `min_x ½ xᵀ H x + qᵀ x  subject to  lower ≤ x ≤ upper`, with `H` symmetric positive definite
//! (at least on the free subspace). Each iteration splits the variables into the *clamped* set
//! (at a bound with the gradient `g = q + Hx` pointing out of the box, or pinned by
//! `lower = upper`) and the *free* set,
//! takes the Newton step on the free set with the clamped ones fixed,
//! `Δx_F = −H_FF⁻¹ (q_F + H_FC x_C) − x_F`, and backtracks along the projected path
//! `x(s) = clamp(x + sΔx)` with an Armijo test (factor 0.1, step ratio 0.6).

/// Outcome of a box-QP solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxQpStatus {
    /// The projected gradient on the free set is below the tolerance.
    Converged,
    /// Every variable is clamped.
    AllClamped,
    /// No descent direction remains (step below the minimum, or zero improvement).
    NoDescent,
    /// Iteration limit reached (the current iterate is still feasible and returned).
    IterationLimit,
    /// `H_FF` is not positive definite.
    NotPositiveDefinite,
    /// `q`, `lower`, `upper` or `x0` is not of the workspace's dimension, an entry of `q` or
    /// `x0` is not finite, or a bound pair is not a [`valid_bound_pair`]; nothing was solved ([`BoxQp::solution`] and
    /// [`BoxQp::free`] still describe the previous solve).
    InvalidInput,
}

/// Whether `[lower, upper]` is a box a bounded problem can use: no NaN, `lower ≤ upper`, and
/// not empty at infinity (`lower < +∞`, `upper > −∞`; there a clamped value would be ±∞ and
/// its difference from the other bound NaN). Infinite bounds on the open side are fine.
pub fn valid_bound_pair(lower: f64, upper: f64) -> bool {
    lower <= upper && lower < f64::INFINITY && upper > f64::NEG_INFINITY
}

/// Workspace for box-QPs of a fixed dimension (allocated once).
#[derive(Debug, Clone)]
pub struct BoxQp {
    n: usize,
    x: Vec<f64>,
    g: Vec<f64>,
    search: Vec<f64>,
    trial: Vec<f64>,
    free: Vec<bool>,
    idx: Vec<usize>,
    /// Cholesky factor of `H_FF` (lower, `nf × nf`, row-major in the first `nf²` entries).
    l: Vec<f64>,
    nf: usize,
    rhs: Vec<f64>,
    /// Iteration cap (default 100).
    pub max_iterations: usize,
    /// Tolerance on the free-set gradient: converged when `‖g_F‖₂ ≤ tolerance·‖m_F‖₂`, with
    /// `g = q + Hx` and `m_i = |q_i| + Σ_j |h_ij x_j|` the magnitude of the terms `g_i` sums
    /// (its rounding scale), both over the free set only (default 1e-12). The test is
    /// relative only, and both norms are taken with the largest `m_i` factored out, so a QP's
    /// solution does not depend on its scale (an absolute floor of 1e-14, before session 24,
    /// stopped a QP with H = 1e-12, q = 9e-15 at its warm start; unscaled squares would
    /// underflow or overflow for that QP times 1e-158 or 1e185).
    pub tolerance: f64,
}

impl BoxQp {
    /// The heap bytes [`new`](Self::new) allocates for `n` variables: `n × n` and six
    /// length-`n` buffers of `f64` and `usize`, and the free set.
    pub fn workspace_bytes(n: usize) -> u64 {
        let n = n as u64;
        n.saturating_mul(n)
            .saturating_add(n.saturating_mul(5))
            .saturating_mul(8)
            .saturating_add(n.saturating_mul(std::mem::size_of::<usize>() as u64 + 1))
    }

    /// Workspace for dimension `n`.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            x: vec![0.0; n],
            g: vec![0.0; n],
            search: vec![0.0; n],
            trial: vec![0.0; n],
            free: vec![true; n],
            idx: vec![0; n],
            l: vec![0.0; n * n],
            nf: 0,
            rhs: vec![0.0; n],
            max_iterations: 100,
            tolerance: 1e-12,
        }
    }

    /// The solution of the last [`solve`](Self::solve).
    pub fn solution(&self) -> &[f64] {
        &self.x
    }

    /// Which variables are free (not clamped) at the solution.
    pub fn free(&self) -> &[bool] {
        &self.free
    }

    fn value(h: &dyn Fn(usize, usize) -> f64, q: &[f64], x: &[f64]) -> f64 {
        let n = x.len();
        let mut v = 0.0;
        for i in 0..n {
            let mut hx = 0.0;
            for j in 0..n {
                hx += h(i, j) * x[j];
            }
            v += x[i] * (0.5 * hx + q[i]);
        }
        v
    }

    /// Factor `H_FF` of the current free set into `self.l`; false when not positive definite.
    fn factor_free(&mut self, h: &dyn Fn(usize, usize) -> f64) -> bool {
        let mut nf = 0;
        for i in 0..self.n {
            if self.free[i] {
                self.idx[nf] = i;
                nf += 1;
            }
        }
        self.nf = nf;
        for a in 0..nf {
            for b in 0..=a {
                let mut s = h(self.idx[a], self.idx[b]);
                for c in 0..b {
                    s -= self.l[a * nf + c] * self.l[b * nf + c];
                }
                if a == b {
                    if !(s > 0.0 && s.is_finite()) {
                        return false;
                    }
                    self.l[a * nf + a] = s.sqrt();
                } else {
                    self.l[a * nf + b] = s / self.l[b * nf + b];
                }
            }
        }
        true
    }

    /// Solve `H_FF y = r` in place on the compressed free-set vector `r` (length `nf`).
    fn solve_free(l: &[f64], nf: usize, r: &mut [f64]) {
        for a in 0..nf {
            let mut s = r[a];
            for c in 0..a {
                s -= l[a * nf + c] * r[c];
            }
            r[a] = s / l[a * nf + a];
        }
        for a in (0..nf).rev() {
            let mut s = r[a];
            for c in (a + 1)..nf {
                s -= l[c * nf + a] * r[c];
            }
            r[a] = s / l[a * nf + a];
        }
    }

    /// Whether a variable at `x` with gradient `g` is in the clamped set: at a bound with the
    /// gradient pointing out of the box, or pinned by `lower = upper`.
    fn clamped(x: f64, g: f64, lower: f64, upper: f64) -> bool {
        (x <= lower && g > 0.0) || (x >= upper && g < 0.0) || lower == upper
    }

    /// Solve the box-QP with Hessian entries `h(i, j)`, linear term `q` and bounds, starting
    /// from `x0` (clamped into the box). Afterwards [`solution`](Self::solution),
    /// [`free`](Self::free) and [`solve_free_rows`](Self::solve_free_rows) refer to it.
    ///
    /// Bounds may be infinite on the open side; every pair must be a [`valid_bound_pair`], and
    /// `q` and `x0` finite ([`BoxQpStatus::InvalidInput`] otherwise, as for slices of the wrong
    /// length: a NaN in `q` made every line search fail and returned the warm start as
    /// `NoDescent`, an infinite one returned it as `Converged`).
    pub fn solve(
        &mut self,
        h: &dyn Fn(usize, usize) -> f64,
        q: &[f64],
        lower: &[f64],
        upper: &[f64],
        x0: &[f64],
    ) -> BoxQpStatus {
        let n = self.n;
        if [q.len(), lower.len(), upper.len(), x0.len()] != [n; 4]
            || lower
                .iter()
                .zip(upper)
                .any(|(&l, &u)| !valid_bound_pair(l, u))
            || !q.iter().chain(x0).all(|v| v.is_finite())
        {
            return BoxQpStatus::InvalidInput;
        }
        for i in 0..n {
            self.x[i] = x0[i].clamp(lower[i], upper[i]);
        }
        let mut value = Self::value(h, q, &self.x);
        let mut status = BoxQpStatus::IterationLimit;
        let mut old_free_valid = false;
        for _ in 0..self.max_iterations {
            // g = q + Hx, and in `search` (free until the step is formed) the magnitude
            // |q_i| + Σ_j |h_ij x_j| of the terms each g_i sums: its rounding scale.
            for i in 0..n {
                let (mut s, mut m) = (q[i], q[i].abs());
                for j in 0..n {
                    let t = h(i, j) * self.x[j];
                    s += t;
                    m += t.abs();
                }
                self.g[i] = s;
                self.search[i] = m;
            }
            // Clamped set: at a bound with the gradient pushing outward, or pinned
            // (lower = upper: no direction to move, whatever the gradient).
            let mut changed = !old_free_valid;
            let mut any_free = false;
            for i in 0..n {
                let clamped = Self::clamped(self.x[i], self.g[i], lower[i], upper[i]);
                if self.free[i] == clamped {
                    changed = true;
                }
                self.free[i] = !clamped;
                any_free |= !clamped;
            }
            if !any_free {
                self.nf = 0;
                status = BoxQpStatus::AllClamped;
                break;
            }
            if changed && !self.factor_free(h) {
                status = BoxQpStatus::NotPositiveDefinite;
                break;
            }
            old_free_valid = true;
            // The test is on the free set alone, relative to the free gradient's own terms: a
            // tolerance scaled by all of ‖q‖ would let the push on clamped variables (their
            // multipliers, however large) hide a free gradient that still buys a decrease.
            // Both norms with the largest m_i factored out (m_i ≥ |g_i|), so that their
            // squares neither underflow (a QP scaled by 1e-160) nor overflow (1e160): the test
            // is the same ratio at every scale. m_F = 0 means g_F = 0.
            let mmax = (0..n)
                .filter(|&i| self.free[i])
                .fold(0.0_f64, |m, i| m.max(self.search[i]));
            let (mut gnorm, mut scale) = (0.0, 0.0);
            if mmax > 0.0 {
                for i in (0..n).filter(|&i| self.free[i]) {
                    let (g, m) = (self.g[i] / mmax, self.search[i] / mmax);
                    gnorm += g * g;
                    scale += m * m;
                }
            }
            if gnorm.sqrt() <= self.tolerance * scale.sqrt() {
                status = BoxQpStatus::Converged;
                break;
            }
            // Newton step on the free set with the clamped variables fixed:
            // Δx_F = −H_FF⁻¹ (q_F + H_FC x_C) − x_F.
            let nf = self.nf;
            for a in 0..nf {
                let i = self.idx[a];
                let mut s = q[i];
                for j in 0..n {
                    if !self.free[j] {
                        s += h(i, j) * self.x[j];
                    }
                }
                self.rhs[a] = s;
            }
            Self::solve_free(&self.l, nf, &mut self.rhs[..nf]);
            self.search.iter_mut().for_each(|v| *v = 0.0);
            for a in 0..nf {
                let i = self.idx[a];
                self.search[i] = -self.rhs[a] - self.x[i];
            }
            let sdotg: f64 = self.search.iter().zip(&self.g).map(|(s, g)| s * g).sum();
            if sdotg >= 0.0 {
                status = BoxQpStatus::NoDescent;
                break;
            }
            // Projected Armijo line search.
            let mut step = 1.0;
            let mut accepted = false;
            while step > 1e-22 {
                for i in 0..n {
                    self.trial[i] = (self.x[i] + step * self.search[i]).clamp(lower[i], upper[i]);
                }
                let vt = Self::value(h, q, &self.trial);
                if (vt - value) / (step * sdotg) >= 0.1 {
                    value = vt;
                    accepted = true;
                    break;
                }
                step *= 0.6;
            }
            if !accepted {
                status = BoxQpStatus::NoDescent;
                break;
            }
            std::mem::swap(&mut self.x, &mut self.trial);
        }
        // Make sure the free-set factor matches the final free set (for the feedback gains).
        if status != BoxQpStatus::AllClamped && status != BoxQpStatus::NotPositiveDefinite {
            let n = self.n;
            for i in 0..n {
                let mut s = q[i];
                for j in 0..n {
                    s += h(i, j) * self.x[j];
                }
                self.g[i] = s;
                self.free[i] = !Self::clamped(self.x[i], s, lower[i], upper[i]);
            }
            if !self.factor_free(h) {
                return BoxQpStatus::NotPositiveDefinite;
            }
        }
        status
    }

    /// For the free set of the last solve, overwrite `rows(i, ·)` for free `i` by
    /// `H_FF⁻¹ rows_F` (column by column; `ncols` columns, `get`/`set` access the matrix), and set
    /// the rows of clamped variables to 0. Used for `K_F = −H_FF⁻¹ Q_ux,F`, `K_C = 0`.
    pub fn solve_free_rows(
        &mut self,
        ncols: usize,
        get: &dyn Fn(usize, usize) -> f64,
        set: &mut dyn FnMut(usize, usize, f64),
    ) {
        let nf = self.nf;
        for c in 0..ncols {
            for a in 0..nf {
                self.rhs[a] = get(self.idx[a], c);
            }
            Self::solve_free(&self.l, nf, &mut self.rhs[..nf]);
            for i in 0..self.n {
                set(i, c, 0.0);
            }
            for a in 0..nf {
                set(self.idx[a], c, self.rhs[a]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Exhaustive reference: every assignment of {free, lower, upper} to the variables; solve
    /// the equality-constrained QP on the free set; keep the feasible one with the lowest value.
    fn exhaustive(h: &[Vec<f64>], q: &[f64], lo: &[f64], hi: &[f64]) -> (Vec<f64>, f64) {
        let n = q.len();
        let mut best = (vec![0.0; n], f64::INFINITY);
        for code in 0..3usize.pow(n as u32) {
            let mut c = code;
            let mut x = vec![0.0; n];
            let mut free = vec![];
            for i in 0..n {
                match c % 3 {
                    0 => free.push(i),
                    1 => x[i] = lo[i],
                    _ => x[i] = hi[i],
                }
                c /= 3;
            }
            // H_FF x_F = −(q_F + H_FC x_C) by Gaussian elimination.
            let nf = free.len();
            let mut a = vec![vec![0.0; nf + 1]; nf];
            for (r, &i) in free.iter().enumerate() {
                for (s, &j) in free.iter().enumerate() {
                    a[r][s] = h[i][j];
                }
                let mut b = -q[i];
                for j in 0..n {
                    if !free.contains(&j) {
                        b -= h[i][j] * x[j];
                    }
                }
                a[r][nf] = b;
            }
            for p in 0..nf {
                let piv = (p..nf)
                    .max_by(|&r, &s| a[r][p].abs().total_cmp(&a[s][p].abs()))
                    .unwrap();
                a.swap(p, piv);
                for r in 0..nf {
                    if r != p {
                        let f = a[r][p] / a[p][p];
                        for s in p..=nf {
                            a[r][s] -= f * a[p][s];
                        }
                    }
                }
            }
            for (r, &i) in free.iter().enumerate() {
                x[i] = a[r][nf] / a[r][r];
            }
            if (0..n).all(|i| x[i] >= lo[i] - 1e-12 && x[i] <= hi[i] + 1e-12) {
                let v = BoxQp::value(&|i, j| h[i][j], q, &x);
                if v < best.1 {
                    best = (x, v);
                }
            }
        }
        best
    }

    #[test]
    fn random_qps_match_exhaustive_enumeration() {
        let mut rng = Rng(0x9E3779B97F4A7C15);
        for trial in 0..400 {
            let n = 1 + trial % 5;
            let b: Vec<Vec<f64>> = (0..n)
                .map(|_| (0..n).map(|_| rng.next() - 0.5).collect())
                .collect();
            let h: Vec<Vec<f64>> = (0..n)
                .map(|i| {
                    (0..n)
                        .map(|j| {
                            (0..n).map(|k| b[i][k] * b[j][k]).sum::<f64>()
                                + if i == j { 0.05 } else { 0.0 }
                        })
                        .collect()
                })
                .collect();
            let q: Vec<f64> = (0..n).map(|_| 4.0 * (rng.next() - 0.5)).collect();
            let lo: Vec<f64> = (0..n).map(|_| -rng.next()).collect();
            let hi: Vec<f64> = (0..n).map(|_| rng.next()).collect();
            let x0: Vec<f64> = (0..n).map(|_| 2.0 * (rng.next() - 0.5)).collect();
            let mut qp = BoxQp::new(n);
            let status = qp.solve(&|i, j| h[i][j], &q, &lo, &hi, &x0);
            assert!(
                matches!(status, BoxQpStatus::Converged | BoxQpStatus::AllClamped),
                "trial {trial}: {status:?}"
            );
            let (xr, vr) = exhaustive(&h, &q, &lo, &hi);
            let v = BoxQp::value(&|i, j| h[i][j], &q, qp.solution());
            assert!(
                (v - vr).abs() <= 1e-10 * (1.0 + vr.abs()),
                "trial {trial}: {v} vs {vr}"
            );
            for i in 0..n {
                assert!(
                    (qp.solution()[i] - xr[i]).abs() <= 1e-9,
                    "trial {trial} x[{i}]"
                );
                assert!(qp.solution()[i] >= lo[i] && qp.solution()[i] <= hi[i]);
            }
        }
    }

    #[test]
    fn bad_inputs_are_reported_not_solved() {
        let h = [[4.0, 1.0], [1.0, 3.0]];
        let mut qp = BoxQp::new(2);
        let (lo, hi) = ([-1.0; 2], [1.0; 2]);
        type Case<'a> = (&'a [f64], &'a [f64], &'a [f64], &'a [f64]);
        let cases: [Case; 12] = [
            // Non-finite linear terms and warm starts.
            (&[1.0, f64::NAN], &lo, &hi, &[0.0; 2]),
            (&[f64::INFINITY, 1.0], &lo, &hi, &[0.0; 2]),
            (&[1.0; 2], &lo, &hi, &[f64::NAN, 0.0]),
            (&[1.0; 2], &lo, &hi, &[0.0, f64::NEG_INFINITY]),
            (&[1.0], &lo, &hi, &[0.0; 2]),
            (&[1.0; 2], &[-1.0], &hi, &[0.0; 2]),
            (&[1.0; 2], &lo, &[1.0; 3], &[0.0; 2]),
            (&[1.0; 2], &lo, &hi, &[0.0]),
            (&[1.0; 2], &[2.0, -1.0], &hi, &[0.0; 2]),
            (&[1.0; 2], &lo, &[1.0, f64::NAN], &[0.0; 2]),
            (
                &[1.0; 2],
                &[f64::INFINITY; 2],
                &[f64::INFINITY; 2],
                &[0.0; 2],
            ),
            (&[1.0; 2], &lo, &[1.0, f64::NEG_INFINITY], &[0.0; 2]),
        ];
        for (i, (q, l, u, x0)) in cases.into_iter().enumerate() {
            let st = qp.solve(&|i, j| h[i][j], q, l, u, x0);
            assert_eq!(st, BoxQpStatus::InvalidInput, "case {i}");
        }
        // The workspace still solves a good problem afterwards.
        let st = qp.solve(&|i, j| h[i][j], &[1.0, -2.0], &lo, &hi, &[0.0; 2]);
        assert_eq!(st, BoxQpStatus::Converged);
    }

    #[test]
    fn unconstrained_interior_is_the_newton_step_and_rows_solve() {
        let h = [[4.0, 1.0], [1.0, 3.0]];
        let q = [1.0, -2.0];
        let mut qp = BoxQp::new(2);
        let inf = [f64::INFINITY; 2];
        let st = qp.solve(&|i, j| h[i][j], &q, &[-f64::INFINITY; 2], &inf, &[0.0; 2]);
        assert_eq!(st, BoxQpStatus::Converged);
        // x = −H⁻¹q = −[3 −1; −1 4]/11 · [1, −2] = [−5/11, 9/11]
        assert!((qp.solution()[0] + 5.0 / 11.0).abs() < 1e-15);
        assert!((qp.solution()[1] - 9.0 / 11.0).abs() < 1e-15);
        let m = [[1.0, 0.0], [0.0, 1.0]];
        let mut out = [[0.0; 2]; 2];
        qp.solve_free_rows(2, &|i, c| m[i][c], &mut |i, c, v| out[i][c] = v);
        assert!((out[0][0] - 3.0 / 11.0).abs() < 1e-15 && (out[1][0] + 1.0 / 11.0).abs() < 1e-15);
        // Clamp the first variable: its rows become 0.
        let st = qp.solve(
            &|i, j| h[i][j],
            &[10.0, 0.0],
            &[-0.5, -5.0],
            &[5.0, 5.0],
            &[0.0; 2],
        );
        assert_eq!(st, BoxQpStatus::Converged);
        assert_eq!(qp.free(), &[false, true]);
        qp.solve_free_rows(2, &|i, c| m[i][c], &mut |i, c, v| out[i][c] = v);
        assert_eq!(out[0], [0.0, 0.0]);
        assert!((out[1][1] - 1.0 / 3.0).abs() < 1e-15);
    }

    /// The stopping test is on the free set alone. Here the clamped variable's push (q₂ = 1e6,
    /// its multiplier) is large and the free gradient small (5e-7) with a small curvature
    /// (1e-4): a tolerance relative to all of ‖q‖ (1e-6) returned the warm start 0 as
    /// converged, 1.25e-9 above the minimum x₁ = −q₁/h₁₁ = −5e-3.
    #[test]
    fn a_large_clamped_gradient_does_not_loosen_the_free_test() {
        let h = [[1e-4, 0.0], [0.0, 1.0]];
        let q = [5e-7, 1e6];
        let mut qp = BoxQp::new(2);
        let st = qp.solve(&|i, j| h[i][j], &q, &[-1.0, 0.0], &[1.0, 1.0], &[0.0; 2]);
        assert_eq!(st, BoxQpStatus::Converged);
        assert_eq!(qp.free(), &[true, false]);
        let x = qp.solution();
        assert!((x[0] + 5e-3).abs() <= 1e-15 && x[1] == 0.0, "{x:?}");
    }

    /// The solution does not depend on the QP's scale: H = 1e-12, q = 9e-15 (minimum at
    /// −q/H = −0.009, inside the box) and the same QP times 1e12 both reach it; an absolute
    /// floor of 1e-14 in the stopping test returned the warm start 0 for the small one.
    #[test]
    fn the_stopping_test_does_not_depend_on_scale() {
        // 1e-158 and 1e185: the squared norms of the raw gradient underflow and overflow.
        for scale in [1.0, 1e12, 1e-100, 1e100, 1e-158, 1e185] {
            let (h, q) = (1e-12 * scale, 9e-15 * scale);
            let mut qp = BoxQp::new(1);
            let st = qp.solve(&|_, _| h, &[q], &[-10.0], &[10.0], &[0.0]);
            assert_eq!(st, BoxQpStatus::Converged, "scale {scale:e}");
            let x = qp.solution()[0];
            assert!((x + 0.009).abs() <= 1e-15, "scale {scale:e}: {x}");
        }
        // A zero gradient at the warm start is converged at once.
        let mut qp = BoxQp::new(1);
        let st = qp.solve(&|_, _| 1.0, &[0.0], &[-1.0], &[1.0], &[0.0]);
        assert_eq!((st, qp.solution()[0]), (BoxQpStatus::Converged, 0.0));
    }

    /// A variable pinned by `lower = upper` is clamped whatever its gradient, also a zero one:
    /// it has no direction to move, so its (here zero) curvature does not enter `H_FF`, and its
    /// row of `H_FF⁻¹ rows_F` is 0.
    #[test]
    fn a_pinned_variable_is_clamped() {
        let h = [[1.0, 0.0], [0.0, 0.0]];
        let mut qp = BoxQp::new(2);
        for g2 in [0.0, 0.3, -0.3] {
            let q = [0.5, g2];
            let st = qp.solve(&|i, j| h[i][j], &q, &[-1.0, 0.0], &[1.0, 0.0], &[0.0; 2]);
            assert_eq!(st, BoxQpStatus::Converged, "q₂ = {g2}");
            assert_eq!(qp.free(), &[true, false]);
            assert_eq!(qp.solution(), &[-0.5, 0.0]);
            let mut out = [[9.0; 1]; 2];
            qp.solve_free_rows(1, &|i, _| [2.0, 3.0][i], &mut |i, c, v| out[i][c] = v);
            assert_eq!(out, [[2.0], [0.0]]);
        }
    }
}
