use ddpkit_ad::{Discretized, DynamicsDerivatives, Integrator};
use ddpkit_linalg::Mat;
use ddpkit_rbd::ocp::ArmDynamics;
use ddpkit_rbd::Model;
use std::hint::black_box;
fn main() {
    let model = Model::panda();
    let dynamics = Discretized::new(
        ArmDynamics::new(model.clone()),
        Integrator::SemiImplicitEuler,
        0.01,
    )
    .unwrap();
    let x: Vec<f64> = [
        0.3, -0.5, 0.2, -2.0, 0.4, 1.7, -0.6, 0.5, -0.2, 0.3, 0.1, -0.4, 0.6, 0.2,
    ]
    .to_vec();
    let u = vec![3.0, -2.0, 1.0, 4.0, 0.5, -0.3, 0.2];
    let mut e = DynamicsDerivatives::new(&dynamics);
    let (mut fx, mut fu) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
    let t0 = std::time::Instant::now();
    for _ in 0..100_000 {
        e.jacobians(&dynamics, black_box(&x), &u, fx.as_mut(), fu.as_mut());
    }
    println!("{:.0} ns", t0.elapsed().as_nanos() as f64 / 1e5);
}
