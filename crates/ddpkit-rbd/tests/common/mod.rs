//! Helpers shared by the rbd integration tests.

use ddpkit_linalg::Mat;

/// Asserts `|got − want| ≤ tol · max|want|` for every entry: agreement relative to the largest
/// entry of the reference (no floor, so small blocks are held to the same relative standard).
pub fn assert_close_to_largest(what: &str, got: &Mat<f64>, want: &Mat<f64>, tol: f64) {
    assert_eq!(
        (got.nrows(), got.ncols()),
        (want.nrows(), want.ncols()),
        "{what}: shape"
    );
    let scale = (0..want.ncols())
        .flat_map(|j| (0..want.nrows()).map(move |i| (i, j)))
        .map(|(i, j)| want[(i, j)].abs())
        .fold(0.0, f64::max);
    for j in 0..want.ncols() {
        for i in 0..want.nrows() {
            let (g, w) = (got[(i, j)], want[(i, j)]);
            assert!(
                (g - w).abs() <= tol * scale,
                "{what}({i},{j}): {g:.15e} vs reference {w:.15e} (tolerance {tol:e} × {scale:.3e})"
            );
        }
    }
}

/// The contracted second-order term `(λᵀf)_zz` of a discretized arm at `(x, u)` three ways —
/// the structured path, the structured path with `f_x, f_u` given (the solver's), and the
/// generic hyper-dual reference — checked against the reference to `tol` relative to the
/// largest entry of each block.
pub fn check_contracted_hessian_three_ways<D: ddpkit_ad::Dynamics>(
    e: &mut ddpkit_ad::DynamicsDerivatives<D>,
    dynamics: &D,
    x: &[f64],
    u: &[f64],
    lambda: &[f64],
    tol: f64,
) {
    let (nx, nu) = (dynamics.nx(), dynamics.nu());
    let blocks = || [Mat::zeros(nx, nx), Mat::zeros(nu, nx), Mat::zeros(nu, nu)];
    let (mut fast, mut given, mut reference) = (blocks(), blocks(), blocks());
    let [a, b, c] = &mut fast;
    e.contracted_hessian(dynamics, x, u, lambda, a.as_mut(), b.as_mut(), c.as_mut());
    let (mut fx, mut fu) = (Mat::zeros(nx, nx), Mat::zeros(nx, nu));
    e.jacobians(dynamics, x, u, fx.as_mut(), fu.as_mut());
    let [a, b, c] = &mut given;
    e.contracted_hessian_given(
        dynamics,
        x,
        u,
        fx.as_ref(),
        fu.as_ref(),
        lambda,
        a.as_mut(),
        b.as_mut(),
        c.as_mut(),
    );
    let [a, b, c] = &mut reference;
    e.contracted_hessian_reference(dynamics, x, u, lambda, a.as_mut(), b.as_mut(), c.as_mut());
    for (i, what) in ["h_xx", "h_ux", "h_uu"].into_iter().enumerate() {
        assert_close_to_largest(what, &fast[i], &reference[i], tol);
        assert_close_to_largest(
            &format!("{what}, f_x/f_u given"),
            &given[i],
            &reference[i],
            tol,
        );
    }
}
