//! The backward pass's dense kernels at the sizes of the pendulum (nx = 2, nu = 1) and the
//! Panda (nx = 14, nu = 7): faer's matmul against the small fixed-loop kernel, and the
//! regularized Cholesky with its two-sided solve.
use criterion::{criterion_group, criterion_main, Criterion};
use ddpkit::linalg::{gemm_faer, gemm_small, Accum, Mat, RegularizedCholesky};
use std::hint::black_box;

fn mat(r: usize, c: usize, seed: usize) -> Mat<f64> {
    Mat::from_fn(r, c, |i, j| {
        ((i * 7 + j * 13 + seed) % 17) as f64 / 17.0 - 0.5
    })
}

fn products(c: &mut Criterion) {
    let mut g = c.benchmark_group("gemm");
    // (m, k, n): f_xᵀ·(V f_x) at 14, f_uᵀ(V f_u), K products, the pendulum's 2×2.
    for (m, k, n) in [
        (2, 2, 2),
        (1, 2, 2),
        (7, 7, 14),
        (14, 7, 14),
        (7, 14, 7),
        (14, 14, 14),
        (28, 28, 28),
    ] {
        let a = mat(m, k, 1);
        let b = mat(k, n, 2);
        let mut d = Mat::zeros(m, n);
        g.bench_function(format!("faer/{m}x{k}x{n}"), |bch| {
            bch.iter(|| {
                gemm_faer(
                    d.as_mut(),
                    Accum::Add,
                    black_box(a.as_ref()),
                    black_box(b.as_ref()),
                    1.0,
                )
            })
        });
        g.bench_function(format!("small/{m}x{k}x{n}"), |bch| {
            bch.iter(|| {
                gemm_small(
                    d.as_mut(),
                    Accum::Add,
                    black_box(a.as_ref()),
                    black_box(b.as_ref()),
                    1.0,
                )
            })
        });
    }
    g.finish();
}

fn cholesky(c: &mut Criterion) {
    let mut g = c.benchmark_group("cholesky");
    for n in [1, 2, 7, 14] {
        let b = mat(n, n, 3);
        let mut a = Mat::zeros(n, n);
        gemm_faer(a.as_mut(), Accum::Replace, b.as_ref(), b.transpose(), 1.0);
        let mut ch = RegularizedCholesky::new(n);
        let rhs0 = mat(n, 15, 4);
        let mut rhs = rhs0.clone();
        g.bench_function(format!("factor+solve/{n}x{n}, 15 rhs"), |bch| {
            bch.iter(|| {
                rhs.copy_from(&rhs0);
                ch.factor(black_box(a.as_ref()), 1.0).unwrap();
                ch.solve_in_place(rhs.as_mut());
            })
        });
    }
    g.finish();
}

criterion_group!(benches, products, cholesky);
criterion_main!(benches);
