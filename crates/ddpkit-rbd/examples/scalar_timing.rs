//! Timing of ABA / RNEA on wide dual-number types (Panda).
use std::hint::black_box;
use std::time::Instant;

use ddpkit_ad::DenseDual;
use ddpkit_rbd::{aba, rnea, Model};
use nalgebra::{SMatrix, SVector};
use num_dual::{Derivative, Dual2SVec64, DualSVec64, HyperDualSVec64};

fn time<T: ddpkit_ad::Scalar>(label: &str, model: &Model, to_t: impl Fn(f64) -> T, iters: usize) {
    let mut data = model.create_data::<T>();
    let q: Vec<T> = [0.3, -0.5, 0.2, -2.0, 0.4, 1.7, -0.6].map(&to_t).to_vec();
    let v: Vec<T> = [0.5, -0.2, 0.3, 0.1, -0.4, 0.6, 0.2].map(&to_t).to_vec();
    let tau: Vec<T> = [3.0, -2.0, 1.0, 4.0, 0.5, -0.3, 0.2].map(&to_t).to_vec();
    let mut run = |name: &str, f: &mut dyn FnMut(&mut ddpkit_rbd::Data<T>)| {
        for _ in 0..iters / 10 {
            f(&mut data);
        }
        let t0 = Instant::now();
        for _ in 0..iters {
            f(&mut data);
        }
        let ns = t0.elapsed().as_nanos() as f64 / iters as f64;
        println!("{label:>16} {name:<6} {ns:>9.0} ns/call");
    };
    run("aba", &mut |d| {
        black_box(aba(model, d, black_box(&q), &v, &tau).unwrap());
    });
    run("rnea", &mut |d| {
        black_box(rnea(model, d, black_box(&q), &v, &tau).unwrap());
    });
}

fn dd<const N: usize>(x: f64) -> DenseDual<N> {
    DenseDual::new(x, [0.5; N])
}
fn dv<const N: usize>(x: f64) -> DualSVec64<N> {
    DualSVec64::new(x, Derivative::some(SVector::from_element(0.5)))
}
fn hv<const M: usize, const N: usize>(x: f64) -> HyperDualSVec64<M, N> {
    HyperDualSVec64::new(
        x,
        Derivative::some(SVector::from_element(0.5)),
        Derivative::some(SMatrix::<f64, 1, N>::from_element(0.5)),
        Derivative::none(),
    )
}
fn d2<const N: usize>(x: f64) -> Dual2SVec64<N> {
    Dual2SVec64::new(
        x,
        Derivative::some(SMatrix::<f64, 1, N>::from_element(0.5)),
        Derivative::none(),
    )
}

fn main() {
    let model = Model::panda();
    let it = 20_000;
    time::<f64>("f64", &model, |x| x, 200_000);
    time::<num_dual::Dual64>("Dual64", &model, |x| num_dual::Dual64::new(x, 1.0), it);
    time::<num_dual::HyperDual64>(
        "HyperDual64",
        &model,
        |x| num_dual::HyperDual64::new(x, 1.0, 1.0, 0.0),
        it,
    );
    time("DenseDual<7>", &model, dd::<7>, it);
    time("DenseDual<8>", &model, dd::<8>, it);
    time("DenseDual<14>", &model, dd::<14>, it);
    time("DenseDual<21>", &model, dd::<21>, it);
    time("DualSVec<4>", &model, dv::<4>, it);
    time("DualSVec<7>", &model, dv::<7>, it);
    time("DualSVec<8>", &model, dv::<8>, it);
    time("DualSVec<14>", &model, dv::<14>, it);
    time("DualSVec<21>", &model, dv::<21>, it);
    time("HDVec<4,4>", &model, hv::<4, 4>, it / 4);
    time("HDVec<7,7>", &model, hv::<7, 7>, it / 4);
    time("HDVec<8,8>", &model, hv::<8, 8>, it / 4);
    time("HDVec<1,21>", &model, hv::<1, 21>, it / 4);
    time("HDVec<7,21>", &model, hv::<7, 21>, it / 10);
    time("Dual2SVec<14>", &model, d2::<14>, it / 10);
    time("Dual2SVec<21>", &model, d2::<21>, it / 10);
}
