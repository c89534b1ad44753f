"""Crocoddyl on the reach problem the project must solve (same costs, same integrator).

Problem (all knots): running cost  dt * ( w_goal/2 |p(q)-p*|^2 + w_x/2 |x-x0|^2 + w_u/2 |u|^2 )
terminal cost  w_term/2 |p(q_N)-p*|^2 ; semi-implicit Euler: v+ = v + dt*a, q+ = q + dt*v+.
Initial guess: u_k = g(q0) for all k, x = rollout of that guess (a feasible start).
Prints one JSON line per solver. Run with OMP_NUM_THREADS=1 for one-thread figures.
Usage: bash setup.sh && /tmp/ddpkit-peers/bin/python croc_reach.py [--solvers fddp,ddp,boxfddp] [--N 100] [--ulim ...]
"""
import argparse, json, time
import os
import numpy as np, pinocchio as pin, crocoddyl
HERE = os.path.dirname(os.path.abspath(__file__))

ap = argparse.ArgumentParser()
ap.add_argument('--urdf', default=os.path.join(HERE, '..', '..', 'crates', 'ddpkit-rbd', 'models', 'panda_arm.urdf'))
ap.add_argument('--frame', default='panda_hand_tcp')
ap.add_argument('--q0', default='0,-0.785398,0,-2.356194,0,1.570796,0.785398')
ap.add_argument('--target', default='0.45,0.3,0.35')
ap.add_argument('--N', type=int, default=100)
ap.add_argument('--dt', type=float, default=0.01)
ap.add_argument('--w', default='1,0.1,0.1,1000')  # w_goal, w_x, w_u, w_term
ap.add_argument('--trials', type=int, default=300)
ap.add_argument('--maxiter', type=int, default=500)
ap.add_argument('--solvers', default='fddp,ddp')
ap.add_argument('--dump', default='')
ap.add_argument('--ulim', default='', help='comma list of |u| bounds (box solvers)')
a = ap.parse_args()

m = pin.buildModelFromUrdf(a.urdf)
state = crocoddyl.StateMultibody(m)
act = crocoddyl.ActuationModelFull(state)
fid = m.getFrameId(a.frame)
q0 = np.array([float(s) for s in a.q0.split(',')])
x0 = np.concatenate([q0, np.zeros(m.nv)])
target = np.array([float(s) for s in a.target.split(',')])
wg, wx, wu, wt = [float(s) for s in a.w.split(',')]

goal = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelFrameTranslation(state, fid, target))
xreg = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelState(state, x0))
ureg = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state))
run = crocoddyl.CostModelSum(state); run.addCost('goal', goal, wg); run.addCost('xreg', xreg, wx); run.addCost('ureg', ureg, wu)
term = crocoddyl.CostModelSum(state); term.addCost('goal', goal, wt)
rm = crocoddyl.IntegratedActionModelEuler(crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, run), a.dt)
tm = crocoddyl.IntegratedActionModelEuler(crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, term), 0.0)
if a.ulim:
    lim = np.array([float(s) for s in a.ulim.split(',')])
    rm.u_lb = -lim; rm.u_ub = lim
problem = crocoddyl.ShootingProblem(x0, [rm] * a.N, tm)
d = m.createData()
g0 = pin.computeGeneralizedGravity(m, d, q0).copy()
if a.ulim:
    g0 = np.clip(g0, -lim, lim)
us0 = [g0.copy() for _ in range(a.N)]
xs0 = problem.rollout(us0)

def stdvec(vectors):
    """The vectors as one std::vector: converted once, here, not inside the timed calls (a
    Python list is converted on every call, about 0.1 ms of each one-iteration solve)."""
    out = crocoddyl.StdVec_VectorXs()
    for v in vectors:
        out.append(v)
    return out

X0, U0 = stdvec(xs0), stdvec(us0)

def make(name):
    return {'fddp': crocoddyl.SolverFDDP, 'ddp': crocoddyl.SolverDDP, 'boxfddp': crocoddyl.SolverBoxFDDP}[name](problem)

for name in a.solvers.split(','):
    s = make(name)
    s.th_stop = 1e-9
    t = time.perf_counter(); ok = s.solve(X0, U0, a.maxiter, False, 1e-9); t_solve = time.perf_counter() - t
    iters = s.iter; cost = s.cost
    dd = problem.terminalData.differential.pinocchio
    pin.framesForwardKinematics(m, dd, s.xs[-1][:m.nq])
    ee = dd.oMf[fid].translation.copy()
    # time of one iteration from the initial guess (Crocoddyl's own benchmark metric)
    s1 = make(name); per = []
    for _ in range(a.trials):
        t = time.perf_counter(); s1.solve(X0, U0, 1, False, 1e-9); per.append(time.perf_counter() - t)
    cd = []
    for _ in range(a.trials):
        t = time.perf_counter(); problem.calcDiff(X0, U0); cd.append(time.perf_counter() - t)
    print(json.dumps(dict(solver='crocoddyl-' + name, converged=bool(ok), iters=iters, cost=cost,
        solve_ms=1e3 * t_solve, iter_ms_median=1e3 * float(np.median(per)), iter_ms_min=1e3 * min(per),
        calcdiff_ms_median=1e3 * float(np.median(cd)), ee_final=ee.tolist(), N=a.N)))
    if a.dump:
        with open(a.dump + '.' + name + '.json', 'w') as f:
            json.dump(dict(xs=[x.tolist() for x in s.xs], us=[u.tolist() for u in s.us], cost=cost), f)
