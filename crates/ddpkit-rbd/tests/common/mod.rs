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
