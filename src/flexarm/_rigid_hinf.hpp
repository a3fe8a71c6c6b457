// The rigid chapter-6 step (RigidHinf / RigidH2 of flexarm/control/hinf.py), shared by the per-sample law
// kernel (control/_laws.cpp, fl_rigid) and the compiled loop (sim/_plant.cpp, law kind 4): one statement
// sequence, so a law stepped sample by sample and a whole rollout in C give the same bits as the Python path
// (no FMA contraction: see flexarm/native.py).
#pragma once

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

}  // namespace flexarm
