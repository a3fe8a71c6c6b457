// The chapter-6 steps of flexarm/control/hinf.py (RigidHinf / RigidH2 and FlexibleHinf), shared by the
// per-sample law kernel (control/_laws.cpp: fl_rigid, fl_hinf) and the compiled loop (sim/_plant.cpp: law
// kinds 4 and 5): one statement sequence each, so a law stepped sample by sample and a whole rollout in C give
// the same bits as the Python path (no FMA contraction: see flexarm/native.py). With them the small helpers
// of flexarm._ordered / control._common they use (dot_rows, along, sgn, motor_w).
#pragma once

#include <cmath>
#include <cstddef>
#include <vector>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

namespace flexarm {

// dot_rows of flexarm._ordered: out = A @ x (A (m, k) row-major), each row summed left to right
inline void dot_rows(int m, int k, const double* A, const double* x, double* out) {
  for (int i = 0; i < m; ++i) {
    const double* row = A + static_cast<std::ptrdiff_t>(i) * k;
    double s = row[0] * x[0];
    for (int j = 1; j < k; ++j) s = s + row[j] * x[j];
    out[i] = s;
  }
}

// derivatives_along's path (control/_common.py): q1(τ), q̇1(τ) of the cubic Taylor path
inline void along(int n, double tau, const double* q1, const double* v1, const double* a1, const double* j1,
                  double* q, double* v) {
  const double c2 = std::pow(tau, 2.0) / 2, c3 = std::pow(tau, 3.0) / 6;
  for (int i = 0; i < n; ++i) {
    q[i] = ((q1[i] + tau * v1[i]) + c2 * a1[i]) + c3 * j1[i];
    v[i] = (v1[i] + tau * a1[i]) + c2 * j1[i];
  }
}

// numpy's sign
inline double sgn(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : (x == 0 ? 0.0 : x)); }

// desired_motor_trajectory (one joint): q2d - q1d and its derivatives
inline void motor_w(double tau, double dtau, double ddtau, double Ks, double dKs, double ddKs, double* w) {
  w[0] = tau / Ks;
  w[1] = (dtau - w[0] * dKs) / Ks;
  w[2] = ((ddtau - 2.0 * w[1] * dKs) - w[0] * ddKs) / Ks;
}

// RigidHinf.torque, (6.2.12)/(6.3.12) + (6.2.19)/(6.3.19), the matrix products summed in order (dot_rows):
//   e = q1 - q1d, ė = q̇1 - q̇1d, (q, v) = (q1, q̇1) when measured else (q1d, q̇1d),
//   τ1 = ((M0(q) + J_add)(q̈1d - K ė) + C0(q, v)(q̇1d - K e)) + G0(q) + D v,   τ2 = -(Ge e + Gv ė),
//   u = τ1 + τ2 and the logged s = ė + K e.
// K, Ge, Gv, Ja (n², row-major), D (n); M0 by CRBA (its upper triangle mirrored, as the Python binding returns
// it), C0 by computeCoriolisMatrix, G0 by computeGeneralizedGravity, all on (model, data); vq, vv (n) scratch.
// u, s: n each.
inline void rigid_hinf(const pinocchio::Model& model, pinocchio::Data& data, int n, const double* q1,
                       const double* v1, const double* rq, const double* rdq, const double* rddq, const double* K,
                       const double* Ge, const double* Gv, const double* Ja, const double* D, bool measured,
                       Eigen::VectorXd& vq, Eigen::VectorXd& vv, double* u, double* s) {
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const double *q = measured ? q1 : rq, *v = measured ? v1 : rdq;
  std::vector<double> e(n), de(n), a(n), b(n), x(n), y(n), c1(n), c2(n);
  for (int i = 0; i < n; ++i) { e[i] = q1[i] - rq[i]; de[i] = v1[i] - rdq[i]; vq[i] = q[i]; vv[i] = v[i]; }
  pinocchio::crba(model, data, Eigen::Ref<const Eigen::VectorXd>(vq));
  data.M.triangularView<Eigen::StrictlyLower>() = data.M.transpose().triangularView<Eigen::StrictlyLower>();
  RowMat M = data.M;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) M(i, j) = M(i, j) + Ja[i * n + j];
  const RowMat C = pinocchio::computeCoriolisMatrix(model, data, vq, vv);
  dot_rows(n, n, K, de.data(), a.data());
  dot_rows(n, n, K, e.data(), b.data());
  for (int i = 0; i < n; ++i) { x[i] = rddq[i] - a[i]; y[i] = rdq[i] - b[i]; }
  dot_rows(n, n, M.data(), x.data(), c1.data());
  dot_rows(n, n, C.data(), y.data(), c2.data());
  const Eigen::VectorXd& G = pinocchio::computeGeneralizedGravity(model, data, vq);
  dot_rows(n, n, Ge, e.data(), x.data());
  dot_rows(n, n, Gv, de.data(), y.data());
  for (int i = 0; i < n; ++i) {
    const double tau1 = ((c1[i] + c2[i]) + G[i]) + D[i] * v[i];
    u[i] = tau1 + -(x[i] + y[i]);
    s[i] = de[i] + b[i];
  }
}

// FlexibleHinf.torque, (6.4.3) + (6.4.6)/(6.4.13), the matrix products summed in order (dot_rows).
// q1, v1, q2, v2 (n each; q1, v1 unread for motor feedback), the reference rows rq, rdq, rddq, r3, r4 (n each),
// K, Ge, Gv (n² each, row-major), P: Jm, Dm, Ks, D0, kp, ρ̄_J, ρ̄_D, ρ̄_K, φ (n each, one after the other).
// feedback 0 link / 1 motor, robust 0 none / 1 sign / 2 boundary, gravity 0 reference / 1 estimate.
// vq, vv, va (n) scratch. Out: u, q2d, s_m, t_robust (n each).
inline void flexible_hinf(const pinocchio::Model& model, pinocchio::Data& data, int n, const double* q1,
                          const double* v1, const double* q2, const double* v2, const double* rq, const double* rdq,
                          const double* rddq, const double* r3, const double* r4, const double* K, const double* Ge,
                          const double* Gv, const double* P, int feedback, int robust, int gravity,
                          Eigen::VectorXd& vq, Eigen::VectorXd& vv, Eigen::VectorXd& va, double* u, double* q2d,
                          double* smo, double* to) {
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const double *Jm = P, *Dm = P + n, *Ks = P + 2 * n, *D0 = P + 3 * n, *kp = P + 4 * n, *rJ = P + 5 * n,
               *rD = P + 6 * n, *rK = P + 7 * n, *phi = P + 8 * n;
  // motor_reference: τ_ff = RNEA(q, v, a) + D0 v along the reference, a = q̈1d + s q⃛1d + ½ s² q1d⁽⁴⁾
  const double h = 1e-4;
  const double taus[3] = {0.0, h, -h};
  std::vector<double> f[3], qt(n), vt(n);
  for (int s = 0; s < 3; ++s) {
    const double ts = taus[s];
    along(n, ts, rq, rdq, rddq, r3, qt.data(), vt.data());
    for (int i = 0; i < n; ++i) { vq[i] = qt[i]; vv[i] = vt[i]; va[i] = (rddq[i] + ts * r3[i]) + 0.5 * ts * ts * r4[i]; }
    const Eigen::VectorXd& tq = pinocchio::rnea(model, data, vq, vv, va);
    f[s].resize(n);
    for (int i = 0; i < n; ++i) f[s][i] = tq[i] + D0[i] * vt[i];
  }
  std::vector<double> tau(n), mq(n), mdq(n), mddq(n), em1(n), em2(n), a(n), b(n), c(n), sm(n), dqrm(n), ddqrm(n),
      e(n), de(n), Kde(n), Ke(n), W(n);
  for (int i = 0; i < n; ++i) {
    tau[i] = f[0][i];
    const double dtau = (f[1][i] - f[2][i]) / (2 * h);
    const double ddtau = ((f[1][i] - 2 * f[0][i]) + f[2][i]) / std::pow(h, 2.0);
    double m[3];
    motor_w(tau[i], dtau, ddtau, Ks[i], 0.0, 0.0, m);
    mq[i] = rq[i] + m[0];
    mdq[i] = rdq[i] + m[1];
    mddq[i] = rddq[i] + m[2];
    em1[i] = q2[i] - mq[i];
    em2[i] = v2[i] - mdq[i];
  }
  dot_rows(n, n, K, em1.data(), a.data());
  dot_rows(n, n, K, em2.data(), b.data());
  for (int i = 0; i < n; ++i) {
    sm[i] = em2[i] + a[i];
    dqrm[i] = mdq[i] - a[i];
    ddqrm[i] = mddq[i] - b[i];
    e[i] = feedback == 0 ? q1[i] - rq[i] : em1[i];
    de[i] = feedback == 0 ? v1[i] - rdq[i] : em2[i];
  }
  // M0, C0 at the reference (crba's upper triangle mirrored, as the Python binding returns it)
  for (int i = 0; i < n; ++i) { vq[i] = rq[i]; vv[i] = rdq[i]; }
  pinocchio::crba(model, data, Eigen::Ref<const Eigen::VectorXd>(vq));
  data.M.triangularView<Eigen::StrictlyLower>() = data.M.transpose().triangularView<Eigen::StrictlyLower>();
  RowMat M0 = data.M;
  RowMat C0 = pinocchio::computeCoriolisMatrix(model, data, vq, vv);
  dot_rows(n, n, K, de.data(), Kde.data());
  dot_rows(n, n, K, e.data(), Ke.data());
  dot_rows(n, n, M0.data(), Kde.data(), a.data());
  dot_rows(n, n, C0.data(), Ke.data(), b.data());
  dot_rows(n, n, Ge, e.data(), c.data());
  std::vector<double> dd(n);
  dot_rows(n, n, Gv, de.data(), dd.data());
  for (int i = 0; i < n; ++i) W[i] = ((a[i] + b[i]) + c[i]) + dd[i];
  for (int i = 0; i < n; ++i) {
    double t = 0.0;
    if (robust != 0) {
      const double amp = (rJ[i] * std::fabs(ddqrm[i]) + rD[i] * std::fabs(dqrm[i])) + rK[i] * std::fabs(mq[i] - rq[i]);
      double sw;
      if (robust == 1) {
        sw = sgn(sm[i]);
      } else {
        sw = sm[i] / phi[i];
        if (!std::isnan(sw)) sw = sw < -1.0 ? -1.0 : (sw > 1.0 ? 1.0 : sw);
      }
      t = amp * sw;
    }
    to[i] = t;
    u[i] = ((((Jm[i] * ddqrm[i] + Dm[i] * dqrm[i]) + tau[i]) - kp[i] * sm[i]) - W[i]) - t;
    q2d[i] = mq[i];
    smo[i] = sm[i];
  }
  if (gravity == 1) {
    for (int i = 0; i < n; ++i) vq[i] = rq[i] + e[i];
    const Eigen::VectorXd g1 = pinocchio::computeGeneralizedGravity(model, data, vq);
    for (int i = 0; i < n; ++i) vq[i] = rq[i];
    const Eigen::VectorXd& g0 = pinocchio::computeGeneralizedGravity(model, data, vq);
    for (int i = 0; i < n; ++i) u[i] = (u[i] + g1[i]) - g0[i];
  }
}

}  // namespace flexarm
