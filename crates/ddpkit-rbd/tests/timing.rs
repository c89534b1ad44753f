//! Rough timing of ABA vs CRBA + Cholesky on the Panda (ignored; no timed assertions).
//!
//! `CARGO_TARGET_DIR=/work/target-rbd cargo test -p ddpkit-rbd --test timing -- --ignored --nocapture`

use std::hint::black_box;
use std::time::Instant;

use ddpkit_rbd::{aba, forward_dynamics_crba, rnea, Model};
use nalgebra::RealField;
use num_dual::{Dual64, HyperDual64};

fn time<T: RealField + Copy>(label: &str, model: &Model, to_t: impl Fn(f64) -> T, iters: usize) {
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
        println!("{label:>12} {name:<22} {ns:>9.0} ns/call");
    };
    run("aba", &mut |d| {
        black_box(aba(model, d, black_box(&q), &v, &tau).unwrap());
    });
    run("forward_dynamics_crba", &mut |d| {
        black_box(forward_dynamics_crba(model, d, black_box(&q), &v, &tau).unwrap());
    });
    run("rnea", &mut |d| {
        black_box(rnea(model, d, black_box(&q), &v, &tau).unwrap());
    });
}

#[test]
#[ignore]
fn timing_aba_vs_crba() {
    let model = Model::panda();
    time::<f64>("f64", &model, |x| x, 200_000);
    time::<Dual64>("Dual64", &model, |x| Dual64::new(x, 1.0), 100_000);
    time::<HyperDual64>(
        "HyperDual64",
        &model,
        |x| HyperDual64::new(x, 1.0, 1.0, 0.0),
        50_000,
    );
}
