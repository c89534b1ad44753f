// Pinocchio 3.9's closed-form dynamics kernels on the Panda, one thread: the reference for
// ddpkit's dual-number kernels (`cargo bench --bench dynamics`). Built and run by
// pin_kernels.sh. Prints one JSON line: the median over 15 batches of the time per call, in µs.
//   rnea, aba, crba: the f64 kernels;
//   rnea_derivatives: computeRNEADerivatives (∂τ/∂q, ∂τ/∂v, M), first order;
//   aba_derivatives: computeABADerivatives (∂q̈/∂q, ∂q̈/∂v, M⁻¹), first order, what Crocoddyl
//     calls per knot;
//   rnea_second_order_derivatives: ComputeRNEASecondOrderDerivatives, the four 7×7×7 tensors
//     ∂²τ/∂q², ∂²τ/∂v², ∂²τ/∂q∂v, ∂M/∂q, in closed form.
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/parsers/urdf.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>
#include <pinocchio/algorithm/aba-derivatives.hpp>
#include <pinocchio/algorithm/rnea-second-order-derivatives.hpp>
#include <chrono>
#include <cstdio>
#include <algorithm>
#include <vector>
#include <functional>
using namespace pinocchio;
// Median over 15 batches of n calls, µs per call.
static double time_us(const std::function<void()>& f, int n) {
  std::vector<double> best;
  for (int r = 0; r < 15; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) f();
    auto t1 = std::chrono::steady_clock::now();
    best.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count() / n);
  }
  std::sort(best.begin(), best.end());
  return best[best.size() / 2];
}
int main(int argc, char** argv) {
  Model model;
  pinocchio::urdf::buildModel(argv[1], model);
  Data data(model);
  srand(1);  // a fixed random state: q in the joint limits, v, a, τ in [-1, 1]
  Eigen::VectorXd q = randomConfiguration(model);
  Eigen::VectorXd v = Eigen::VectorXd::Random(model.nv), a = Eigen::VectorXd::Random(model.nv),
                  tau = Eigen::VectorXd::Random(model.nv);
  const int nv = model.nv;
  Eigen::Tensor<double, 3> d2qq(nv, nv, nv), d2vv(nv, nv, nv), d2qv(nv, nv, nv), d2aq(nv, nv, nv);
  d2qq.setZero(); d2vv.setZero(); d2qv.setZero(); d2aq.setZero();
  double s = 0;
  auto t_rnea = time_us([&] { s += rnea(model, data, q, v, a)[0]; }, 20000);
  auto t_aba = time_us([&] { s += aba(model, data, q, v, tau, Convention::WORLD)[0]; }, 20000);
  auto t_crba = time_us([&] { s += crba(model, data, q, Convention::WORLD)(0, 0); }, 20000);
  auto t_drnea = time_us([&] { computeRNEADerivatives(model, data, q, v, a); s += data.dtau_dq(0, 0); }, 20000);
  auto t_daba = time_us([&] { computeABADerivatives(model, data, q, v, tau); s += data.ddq_dq(0, 0); }, 20000);
  auto t_d2rnea = time_us([&] { ComputeRNEASecondOrderDerivatives(model, data, q, v, a, d2qq, d2vv, d2qv, d2aq); s += d2qq(0, 0, 0); }, 2000);
  std::printf("{\"rnea_us\": %.3f, \"aba_us\": %.3f, \"crba_us\": %.3f, \"rnea_derivatives_us\": %.3f, "
              "\"aba_derivatives_us\": %.3f, \"rnea_second_order_derivatives_us\": %.3f, \"checksum\": %g}\n",
              t_rnea, t_aba, t_crba, t_drnea, t_daba, t_d2rnea, s);
}
