use ddpkit_ad::{Discretized, DynamicsDerivatives, Integrator};
use ddpkit_linalg::Mat;
use ddpkit_rbd::ocp::ArmDynamics;
use ddpkit_rbd::Model;
use std::hint::black_box;
fn main() {
    let mode = std::env::args().nth(1).unwrap_or("jac".into());
    let iters = 50_000;
    let model = Model::panda();
    let dynamics = Discretized::new(ArmDynamics::new(model.clone()), Integrator::SemiImplicitEuler, 0.01).unwrap();
    let x: Vec<f64> = [0.3, -0.5, 0.2, -2.0, 0.4, 1.7, -0.6, 0.5, -0.2, 0.3, 0.1, -0.4, 0.6, 0.2].to_vec();
    let u = vec![3.0, -2.0, 1.0, 4.0, 0.5, -0.3, 0.2];
    let mut e = DynamicsDerivatives::new(&dynamics);
    let (mut fx, mut fu) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
    let mut data = model.create_data::<ddpkit_ad::DenseDualWs>();
    let to = |x: f64| ddpkit_ad::DenseDualWs::new(x, [0.5; 14]);
    let q: Vec<_> = x[..7].iter().map(|&x| to(x)).collect();
    let v: Vec<_> = x[7..].iter().map(|&x| to(x)).collect();
    let a: Vec<_> = u.iter().map(|&x| to(x)).collect();
    let mut best = f64::MAX;
    for _ in 0..10 {
        let t0 = std::time::Instant::now();
        for _ in 0..iters / 10 {
            match mode.as_str() {
                "jac" => e.jacobians(&dynamics, black_box(&x), &u, fx.as_mut(), fu.as_mut()),
                _ => {
                    black_box(ddpkit_rbd::rnea(&model, &mut data, black_box(&q), &v, &a).unwrap());
                }
            }
        }
        best = best.min(t0.elapsed().as_nanos() as f64 / (iters / 10) as f64);
    }
    println!("{mode} min {best:.0} ns");
}
