//! What a dual number costs: ABA and RNEA on the Panda, in `f64` and on every scalar type the
//! rigid-body code supports (num-dual's `Dual64`, `HyperDual64`, `DualSVec64<N>`,
//! `HyperDualSVec64<M, N>`, `Dual2SVec64<N>`, and the project's `DenseDual<N>`).
//!
//! This is the measurement behind the choice of `DenseDual` for the derivative engines
//! (docs/algorithms.md §2.4): num-dual's vector duals keep their derivative part in an
//! `Option`, checked at every operation. Every type is one more monomorphization of the whole
//! of ABA and RNEA, so this is a bench (`cargo test` does not build it) of its own:
//!
//! `cargo bench --bench scalar_types -- --warm-up-time 1 --measurement-time 2`
use criterion::{criterion_group, criterion_main, Criterion};
use ddpkit::ad::num_dual::{
    Derivative, Dual2SVec64, Dual64, DualSVec64, HyperDual64, HyperDualSVec64,
};
use ddpkit::ad::{DenseDual, Scalar};
use ddpkit::rbd::{aba, rnea, Model};
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;

const Q: [f64; 7] = [0.3, -0.5, 0.2, -2.0, 0.4, 1.7, -0.6];
const V: [f64; 7] = [0.5, -0.2, 0.3, 0.1, -0.4, 0.6, 0.2];
const TAU: [f64; 7] = [3.0, -2.0, 1.0, 4.0, 0.5, -0.3, 0.2];

/// ABA and RNEA on scalar `T`, every input lifted by `lift`: the vector types' derivative
/// parts all 0.5, so no part is structurally zero; `Dual64` and `HyperDual64` seeded with 1
/// (`HyperDual64`'s second-order part 0).
fn time<T: Scalar>(c: &mut Criterion, label: &str, model: &Model, lift: impl Fn(f64) -> T) {
    let mut data = model.create_data::<T>();
    let q: Vec<T> = Q.map(&lift).to_vec();
    let v: Vec<T> = V.map(&lift).to_vec();
    let tau: Vec<T> = TAU.map(&lift).to_vec();
    let mut g = c.benchmark_group("scalar types");
    g.bench_function(format!("aba/{label}"), |b| {
        b.iter(|| black_box(aba(model, &mut data, black_box(&q), &v, &tau).unwrap()[0]))
    });
    g.bench_function(format!("rnea/{label}"), |b| {
        b.iter(|| black_box(rnea(model, &mut data, black_box(&q), &v, &tau).unwrap()[0]))
    });
    g.finish();
}

fn dense<const N: usize>(x: f64) -> DenseDual<N> {
    DenseDual::new(x, [0.5; N])
}
fn vector<const N: usize>(x: f64) -> DualSVec64<N> {
    DualSVec64::new(x, Derivative::some(SVector::from_element(0.5)))
}
fn hyper<const M: usize, const N: usize>(x: f64) -> HyperDualSVec64<M, N> {
    HyperDualSVec64::new(
        x,
        Derivative::some(SVector::from_element(0.5)),
        Derivative::some(SMatrix::<f64, 1, N>::from_element(0.5)),
        Derivative::none(),
    )
}
fn second<const N: usize>(x: f64) -> Dual2SVec64<N> {
    Dual2SVec64::new(
        x,
        Derivative::some(SMatrix::<f64, 1, N>::from_element(0.5)),
        Derivative::none(),
    )
}

fn scalar_types(c: &mut Criterion) {
    let m = Model::panda();
    time::<f64>(c, "f64", &m, |x| x);
    time(c, "Dual64", &m, |x| Dual64::new(x, 1.0));
    time(c, "HyperDual64", &m, |x| HyperDual64::new(x, 1.0, 1.0, 0.0));
    time(c, "DenseDual<7>", &m, dense::<7>);
    time(c, "DenseDual<8>", &m, dense::<8>);
    time(c, "DenseDual<14>", &m, dense::<14>);
    time(c, "DenseDual<21>", &m, dense::<21>);
    time(c, "DualSVec64<4>", &m, vector::<4>);
    time(c, "DualSVec64<7>", &m, vector::<7>);
    time(c, "DualSVec64<8>", &m, vector::<8>);
    time(c, "DualSVec64<14>", &m, vector::<14>);
    time(c, "DualSVec64<21>", &m, vector::<21>);
    time(c, "HyperDualSVec64<4,4>", &m, hyper::<4, 4>);
    time(c, "HyperDualSVec64<7,7>", &m, hyper::<7, 7>);
    time(c, "HyperDualSVec64<8,8>", &m, hyper::<8, 8>);
    time(c, "HyperDualSVec64<1,21>", &m, hyper::<1, 21>);
    time(c, "HyperDualSVec64<7,21>", &m, hyper::<7, 21>);
    time(c, "Dual2SVec64<14>", &m, second::<14>);
    time(c, "Dual2SVec64<21>", &m, second::<21>);
}

criterion_group!(benches, scalar_types);
criterion_main!(benches);
