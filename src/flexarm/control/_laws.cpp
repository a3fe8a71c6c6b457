// Compiled per-sample steps of the chapter 3-4 laws (analytic mode), see flexarm/control/_native.py.
//
// Each step does the same operations, in the same order, as the law's Python path (AdaptiveController and
// RobustController.__call__ with derivatives="analytic", through flexarm.control._common's link_jet,
// derivatives_along, shift, dot_rows, dot_cols and desired_motor_trajectory): with no FMA contraction
// (-ffp-contract=off), Pinocchio's own template instantiations and, for the Slotine-Li link regressor, Pinocchio's
// statements split at q (flexarm/_pinocchio_split.hpp: one set of joint transforms for its two passes, only the
// base columns carried up the chain) the results are bitwise identical (tested in tests/test_native_laws.py, on
// an arm with every joint type the split covers). Plain C ABI (loaded with ctypes): no Python headers.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include "../_pinocchio_model.hpp"
#include "../_pinocchio_split.hpp"
#include "../_hinf_steps.hpp"

namespace {
using Vec = Eigen::VectorXd;
using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
// Pinocchio's algorithms take their vectors as Eigen::Ref<const VectorXd>: that is the instantiation
// libpinocchio_default ships (declared extern with PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION), so this file
// links to it instead of compiling its own (aba or crba called with a VectorXd would instantiate them).
using CRef = Eigen::Ref<const Vec>;

struct Laws {
  pinocchio::Model model, jet, model0;  // model0: the law's model with gravity off
  pinocchio::Data data, jdata, data0;
  int n = 0, p = 0, r = 0, r1 = 0;
  std::vector<long> cols;
  Vec zero, vq, vv, va, vt, vw;
  Mat Ya, Ym;
  bool split = false;               // every joint of the model covered by flexarm::split
  flexarm::split::SlotineLi slotine_li;  // the link regressor split at q (when split)

  // Y_1 (n, r1) row-major: [Y_b(q, v, a, v_ref) | diag(v_ref)] in two passes (_common.link_regressor):
  // Y(q, (v + vr)/2, a) - Y0(q, (v - vr)/2, 0) (Y0: gravity off), then the base columns.
  void link_regressor(const double* q, const double* v, const double* a, const double* vr, double* out) {
    for (int i = 0; i < n; ++i) { vq[i] = q[i]; va[i] = a[i]; vv[i] = (v[i] + vr[i]) * 0.5; }
    if (split) {  // the same bits as the two calls below
      for (int i = 0; i < n; ++i) vw[i] = (v[i] - vr[i]) * 0.5;
      slotine_li.compute(model, vq, vv, va, vw, zero, out, r1);
      for (int i = 0; i < n; ++i) {
        double* row = out + static_cast<std::ptrdiff_t>(i) * r1;
        for (int k = 0; k < n; ++k) row[r + k] = (k == i) ? vr[i] : 0.0;
      }
      return;
    }
    Ya = flexarm::joint_torque_regressor(model, data, vq, vv, va);
    for (int i = 0; i < n; ++i) vv[i] = (v[i] - vr[i]) * 0.5;
    Ym = flexarm::joint_torque_regressor(model0, data0, vq, vv, zero);
    for (int i = 0; i < n; ++i) {
      double* row = out + static_cast<std::ptrdiff_t>(i) * r1;
      for (int k = 0; k < r; ++k) {
        const long c = cols[k];
        row[k] = Ya(i, c) - Ym(i, c);
      }
      for (int k = 0; k < n; ++k) row[r + k] = (k == i) ? vr[i] : 0.0;
    }
  }

  // link_jet's acc: ABA(a, b, Ks (c - a) - D b) of the jet model
  void acc(const double* a, const double* b, const double* c, const double* Ks, const double* D, double* out) {
    for (int i = 0; i < n; ++i) { vq[i] = a[i]; vv[i] = b[i]; vt[i] = Ks[i] * (c[i] - a[i]) - D[i] * b[i]; }
    pinocchio::aba(jet, jdata, CRef(vq), CRef(vv), CRef(vt));
    for (int i = 0; i < n; ++i) out[i] = jdata.ddq[i];
  }

  // link_jet (h = 1e-6): a1 and the central difference j1
  void link_jet(const double* q1, const double* v1, const double* q2, const double* v2, const double* Ks,
                const double* D, double* a1, double* j1) {
    const double h = 1e-6;
    std::vector<double> A(n), B(n), C(n), fp(n), fm(n);
    acc(q1, v1, q2, Ks, D, a1);
    for (int i = 0; i < n; ++i) { A[i] = q1[i] + h * v1[i]; B[i] = v1[i] + h * a1[i]; C[i] = q2[i] + h * v2[i]; }
    acc(A.data(), B.data(), C.data(), Ks, D, fp.data());
    for (int i = 0; i < n; ++i) { A[i] = q1[i] - h * v1[i]; B[i] = v1[i] - h * a1[i]; C[i] = q2[i] - h * v2[i]; }
    acc(A.data(), B.data(), C.data(), Ks, D, fm.data());
    for (int i = 0; i < n; ++i) j1[i] = (fp[i] - fm[i]) / (2 * h);
  }
};

// _common.shift: (q, q̇, q̈) of the reference at t + dt by its 4th-order Taylor expansion, left to right
void shift(int n, const double* R, double dt, double* q, double* dq, double* ddq) {
  const double *q0 = R, *d1 = R + n, *d2 = R + 2 * n, *d3 = R + 3 * n, *d4 = R + 4 * n;
  if (dt == 0.0) {
    for (int i = 0; i < n; ++i) { q[i] = q0[i]; dq[i] = d1[i]; ddq[i] = d2[i]; }
    return;
  }
  const double c1 = dt, c2 = std::pow(dt, 2.0) / 2.0, c3 = std::pow(dt, 3.0) / 6.0, c4 = std::pow(dt, 4.0) / 24.0;
  for (int i = 0; i < n; ++i) {
    q[i] = (((q0[i] + c1 * d1[i]) + c2 * d2[i]) + c3 * d3[i]) + c4 * d4[i];
    dq[i] = ((d1[i] + c1 * d2[i]) + c2 * d3[i]) + c3 * d4[i];
    ddq[i] = (d2[i] + c1 * d3[i]) + c2 * d4[i];
  }
}

// derivatives_along's path: q1(τ), q̇1(τ) (_hinf_steps.hpp)
using flexarm::along;

// dot_rows: A @ x (A (m, k) row-major), each row summed left to right (_hinf_steps.hpp, shared with the loop)
using flexarm::dot_rows;

// dot_cols: A.T @ x (A (m, k) row-major), each column summed top to bottom
void dot_cols(int m, int k, const double* A, const double* x, double* out) {
  for (int j = 0; j < k; ++j) out[j] = A[j] * x[0];
  for (int i = 1; i < m; ++i) {
    const double* row = A + static_cast<std::ptrdiff_t>(i) * k;
    for (int j = 0; j < k; ++j) out[j] = out[j] + row[j] * x[i];
  }
}

using flexarm::sgn;  // numpy's sign (_hinf_steps.hpp)

// desired_motor_trajectory (one joint): q2d - q1d and its derivatives (_hinf_steps.hpp)
using flexarm::motor_w;

// _common.vdot: Σ a_i b_i summed left to right
double vdot(int n, const double* a, const double* b) {
  double s = a[0] * b[0];
  for (int i = 1; i < n; ++i) s = s + a[i] * b[i];
  return s;
}

// s1ᵀ M(q1) s1 as the laws' Python _lyapunov sums it: vdot(dot_cols(M, s1), s1), M by CRBA (mirrored)
double quad_mass(Laws& L, const double* q1, const double* s1) {
  const int n = L.n;
  for (int i = 0; i < n; ++i) L.vq[i] = q1[i];
  pinocchio::crba(L.model, L.data, CRef(L.vq));
  L.data.M.triangularView<Eigen::StrictlyLower>() = L.data.M.transpose().triangularView<Eigen::StrictlyLower>();
  const Mat M = L.data.M;
  std::vector<double> t(n);
  dot_cols(n, n, M.data(), s1, t.data());
  return vdot(n, t.data(), s1);
}

// ½ (s1ᵀ M s1 + s2ᵀ Jm s2) and ½ deᵀ Ks de, de = (q1d - q1) - (q2d - q2), with the truth's Jm, Ks
void lyapunov_parts(Laws& L, const double* q1, const double* q2, const double* q1d, const double* q2d,
                    const double* s1, const double* s2, const double* Jm, const double* Ks, double* Vs, double* Ve) {
  const int n = L.n;
  std::vector<double> js(n), de(n), kde(n);
  for (int i = 0; i < n; ++i) {
    js[i] = Jm[i] * s2[i];
    de[i] = (q1d[i] - q1[i]) - (q2d[i] - q2[i]);
    kde[i] = Ks[i] * de[i];
  }
  const double qm = quad_mass(L, q1, s1);
  *Vs = qm + vdot(n, s2, js.data());
  *Ve = vdot(n, de.data(), kde.data());
}
}  // namespace

extern "C" {

int fl_abi_version() { return 5; }

// The kernels of the law's model and its jet model, each described by (ints, reals)
// (flexarm.native.model_arrays, see _pinocchio_model.hpp), with the regressor's r base columns cols.
// nullptr when the arrays do not describe two n-joint models or a column is out of range.
void* fl_create(const std::int64_t* ints, std::size_t n_ints, const double* reals, std::size_t n_reals,
                const std::int64_t* jet_ints, std::size_t jet_n_ints, const double* jet_reals,
                std::size_t jet_n_reals, int n, const long* cols, int r) {
  try {
    Laws* L = new Laws();
    if (!flexarm::build_model(ints, n_ints, reals, n_reals, L->model).empty() ||
        !flexarm::build_model(jet_ints, jet_n_ints, jet_reals, jet_n_reals, L->jet).empty() || L->model.nq != n ||
        L->model.nv != n || L->jet.nq != n || L->jet.nv != n) {
      delete L;
      return nullptr;
    }
    L->data = pinocchio::Data(L->model);
    L->model0 = L->model;
    L->model0.gravity.setZero();
    L->data0 = pinocchio::Data(L->model0);
    L->jdata = pinocchio::Data(L->jet);
    L->n = n;
    L->p = 10 * (L->model.njoints - 1);
    L->r = r;
    L->r1 = r + n;
    L->cols.assign(cols, cols + r);
    for (long c : L->cols)
      if (c < 0 || c >= L->p) { delete L; return nullptr; }
    L->zero = Vec::Zero(n);
    L->vq = Vec::Zero(n);
    L->vv = Vec::Zero(n);
    L->va = Vec::Zero(n);
    L->vt = Vec::Zero(n);
    L->vw = Vec::Zero(n);
    L->split = true;
    for (pinocchio::JointIndex j = 1; j < (pinocchio::JointIndex)L->model.njoints; ++j)
      if (!flexarm::split::Split::covers(L->model.joints[j])) L->split = false;
    if (L->split) L->slotine_li.setup(L->model, L->cols);
    return L;
  } catch (...) {
    return nullptr;
  }
}

void fl_destroy(void* h) { delete static_cast<Laws*>(h); }

void fl_link_regressor(void* h, const double* q, const double* v, const double* a, const double* vr, double* out) {
  static_cast<Laws*>(h)->link_regressor(q, v, a, vr, out);
}

void fl_link_jet(void* h, const double* q1, const double* v1, const double* q2, const double* v2, const double* Ks,
                 const double* D, double* a1, double* j1) {
  static_cast<Laws*>(h)->link_jet(q1, v1, q2, v2, Ks, D, a1, j1);
}

// AdaptiveController.__call__, analytic mode.
// in: q1, v1, q2, v2 (n each), reference rows q, q̇, q̈, q⁽³⁾, q⁽⁴⁾ (5n), P̂ (size = 3n + r1 + n... laid out
// [Ks (n) | link (r1) | Jm (n), Dm (n)]), gain (size), lam, kd1, kd2, jet Ks, jet D (n each);
// eden = λ1 e^(-λ2 (t - t0)) or < 0 for no ε term.
// out: u, q2d, dq2d, ddq2d, s1, s2 (n each), rate (size), Y (n r1).
void fl_adaptive(void* hd, const double* in, double eden, double* out) {
  Laws& L = *static_cast<Laws*>(hd);
  const int n = L.n, r1 = L.r1, size = 3 * n + r1 + n;  // Ks n, link r1, motor 2n
  (void)size;
  const int sz = n + r1 + 2 * n;
  const double *q1 = in, *v1 = in + n, *q2 = in + 2 * n, *v2 = in + 3 * n, *R = in + 4 * n;
  const double *P = in + 9 * n, *G = P + sz, *lam = G + sz, *kd1 = lam + n, *kd2 = kd1 + n, *jKs = kd2 + n,
               *jD = jKs + n, *tJm = jD + n, *tKs = tJm + n, *ks_min = tKs + n;
  const double Ts = ks_min[n], vflag = ks_min[n + 1];
  const double *ks = P, *pl = P + n, *jm = P + n + r1, *dm = P + 2 * n + r1;
  const double *gk = G, *gl = G + n;
  const double* rq = R;
  const double* rdq = R + n;
  double *u = out, *q2d = out + n, *dq2d = out + 2 * n, *ddq2d = out + 3 * n, *s1o = out + 4 * n,
         *s2o = out + 5 * n, *rate = out + 6 * n, *Yo = rate + sz;

  std::vector<double> a1(n), j1(n);
  L.link_jet(q1, v1, q2, v2, jKs, jD, a1.data(), j1.data());
  const double h = 1e-4;
  const int F = n * r1 + n;
  std::vector<double> f[3];
  const double taus[3] = {0.0, h, -h};
  std::vector<double> qt(n), vt(n), sq(n), sdq(n), sddq(n), vr1(n), ar1(n);
  for (int s = 0; s < 3; ++s) {
    f[s].resize(F);
    along(n, taus[s], q1, v1, a1.data(), j1.data(), qt.data(), vt.data());
    shift(n, R, taus[s], sq.data(), sdq.data(), sddq.data());
    for (int i = 0; i < n; ++i) {
      vr1[i] = sdq[i] + lam[i] * (sq[i] - qt[i]);
      ar1[i] = sddq[i] + lam[i] * (sdq[i] - vt[i]);
    }
    L.link_regressor(qt.data(), vt.data(), ar1.data(), vr1.data(), f[s].data());
    for (int i = 0; i < n; ++i) f[s][n * r1 + i] = vr1[i] - vt[i];
  }
  std::vector<double> F0(f[0]), dF(F), ddF(F);
  for (int k = 0; k < F; ++k) {
    dF[k] = (f[1][k] - f[2][k]) / (2 * h);
    ddF[k] = ((f[1][k] - 2 * F0[k]) + f[2][k]) / std::pow(h, 2.0);
  }
  const double *Y = F0.data(), *dY = dF.data(), *ddY = ddF.data();
  const double *s1 = Y + n * r1, *ds1 = dY + n * r1, *dds1 = ddY + n * r1;
  std::vector<double> t1(r1), t2(r1), dpl(r1), ddpl(r1), dY2(n * r1);
  dot_cols(n, r1, Y, s1, t1.data());
  for (int k = 0; k < r1; ++k) dpl[k] = gl[k] * t1[k];
  dot_cols(n, r1, dY, s1, t1.data());
  dot_cols(n, r1, Y, ds1, t2.data());
  for (int k = 0; k < r1; ++k) ddpl[k] = gl[k] * (t1[k] + t2[k]);
  for (int k = 0; k < n * r1; ++k) dY2[k] = 2 * dY[k];
  std::vector<double> a(n), b(n), c(n), tau(n), dtau(n), ddtau(n);
  dot_rows(n, r1, Y, pl, a.data());
  for (int i = 0; i < n; ++i) tau[i] = a[i] + kd1[i] * s1[i];
  dot_rows(n, r1, dY, pl, a.data());
  dot_rows(n, r1, Y, dpl.data(), b.data());
  for (int i = 0; i < n; ++i) dtau[i] = (a[i] + b[i]) + kd1[i] * ds1[i];
  dot_rows(n, r1, ddY, pl, a.data());
  dot_rows(n, r1, dY2.data(), dpl.data(), b.data());
  dot_rows(n, r1, Y, ddpl.data(), c.data());
  for (int i = 0; i < n; ++i) ddtau[i] = ((a[i] + b[i]) + c[i]) + kd1[i] * dds1[i];

  std::vector<double> w(n), sigma(n), dw(n), dks(n), s2(n), E(n, 0.0), ds2(n), ddks(n);
  for (int i = 0; i < n; ++i) {
    w[i] = tau[i] / ks[i];
    sigma[i] = ((s1[i] - rdq[i]) - lam[i] * ((rq[i] + w[i]) - q2[i])) + v2[i];
    const double w2 = w[i] * w[i];
    dw[i] = (dtau[i] + gk[i] * w2 * sigma[i]) / (ks[i] + gk[i] * w2);
    dks[i] = -gk[i] * w[i] * (sigma[i] - dw[i]);
    s2[i] = ((rdq[i] + dw[i]) + lam[i] * ((rq[i] + w[i]) - q2[i])) - v2[i];
  }
  if (eden >= 0) {  // ε(s2, t)(s1ᵀ K_D1 s1) of (3.3.2), the norm and the quadratic form summed in order
    double nn = s2[0] * s2[0], qf = s1[0] * (kd1[0] * s1[0]);
    for (int i = 1; i < n; ++i) { nn = nn + s2[i] * s2[i]; qf = qf + s1[i] * (kd1[i] * s1[i]); }
    const double den = std::sqrt(nn) + eden;
    for (int i = 0; i < n; ++i) E[i] = s2[i] / den * qf;
  }
  for (int i = 0; i < n; ++i) {
    ds2[i] = (((-(dm[i] + kd2[i]) * s2[i] - E[i]) - ks[i] * w[i]) + jKs[i] * (q2[i] - q1[i])) / jm[i];
    ddks[i] = -gk[i] * (dw[i] * (s1[i] - s2[i]) + w[i] * (ds1[i] - ds2[i]));
  }
  std::vector<double> t3(r1);
  dot_cols(n, r1, Y, s1, t3.data());
  for (int i = 0; i < n; ++i) {
    double m[3];
    motor_w(tau[i], dtau[i], ddtau[i], ks[i], dks[i], ddks[i], m);
    q2d[i] = rq[i] + m[0];
    dq2d[i] = rdq[i] + m[1];
    ddq2d[i] = R[2 * n + i] + m[2];
    const double vr2 = dq2d[i] + lam[i] * (q2d[i] - q2[i]);
    const double ar2 = ddq2d[i] + lam[i] * (dq2d[i] - v2[i]);
    u[i] = (((jm[i] * ar2 + dm[i] * vr2) + ks[i] * (q2d[i] - rq[i])) + kd2[i] * s2[i]) + E[i];
    s1o[i] = s1[i];
    s2o[i] = s2[i];
    rate[i] = (rq[i] - q2d[i]) * (s1[i] - s2[i]);
    rate[n + r1 + i] = ar2 * s2[i];
    rate[2 * n + r1 + i] = vr2 * s2[i];
  }
  for (int k = 0; k < r1; ++k) rate[n + k] = t3[k];
  for (int k = 0; k < n * r1; ++k) Yo[k] = Y[k];
  // adaptation: P̂ + T Γ rate (forward Euler), K̂s projected (np.maximum: NaN propagates)
  double* pn = Yo + n * r1;
  for (int k = 0; k < sz; ++k) pn[k] = P[k] + Ts * G[k] * rate[k];
  for (int i = 0; i < n; ++i) pn[i] = (std::isnan(pn[i]) || pn[i] >= ks_min[i]) ? pn[i] : ks_min[i];
  double* V = pn + sz;
  V[0] = V[1] = 0.0;
  if (vflag != 0.0) {
    double vs, ve;
    lyapunov_parts(L, q1, q2, rq, q2d, s1o, s2o, tJm, tKs, &vs, &ve);
    V[0] = 0.5 * vs;
    V[1] = 0.5 * ve;
  }
}

// RobustController._row1 at one point of the path: τ, K̂s (and U_p1, w, ξ1 at τ = 0)
namespace {
void row1(Laws& L, const double* q1, const double* v1, const double* sq, const double* sdq, const double* sddq,
          const double* lam, const double* kd1, const double* rho1, const double* pbar1, const double* ksbar,
          const double* rhok, double d, double* Y, double* tau, double* ks_hat, double* up1, double* s1, double* w,
          double* xi) {
  const int n = L.n, r1 = L.r1;
  std::vector<double> vr1(n), ar1(n), p(r1), a(n);
  for (int i = 0; i < n; ++i) {
    vr1[i] = sdq[i] + lam[i] * (sq[i] - q1[i]);
    ar1[i] = sddq[i] + lam[i] * (sdq[i] - v1[i]);
    s1[i] = vr1[i] - v1[i];
  }
  L.link_regressor(q1, v1, ar1.data(), vr1.data(), Y);
  dot_cols(n, r1, Y, s1, xi);
  for (int k = 0; k < r1; ++k) {
    up1[k] = rho1[k] * xi[k] / (std::fabs(xi[k]) + d);
    p[k] = pbar1[k] + up1[k];
  }
  dot_rows(n, r1, Y, p.data(), a.data());
  for (int i = 0; i < n; ++i) {
    tau[i] = a[i] + kd1[i] * s1[i];
    // implicit_motor_offset
    const double alpha = std::fabs(s1[i]), mag = std::fabs(tau[i]);
    const double c = rhok[i] * sgn(s1[i] * tau[i]);
    const double A = alpha * (ksbar[i] - c);
    const double B = ksbar[i] * d - mag * alpha;
    const double disc = std::sqrt(B * B + 4.0 * A * mag * d);
    double m = (B >= 0) ? 2.0 * mag * d / (B + disc) : (disc - B) / (2.0 * (A > 0 ? A : 1.0));
    if (!(mag > 0)) m = 0.0;
    w[i] = sgn(tau[i]) * m;
    const double z = s1[i] * w[i];
    ks_hat[i] = ksbar[i] - rhok[i] * z / (std::fabs(z) + d);
  }
}
}  // namespace

// RobustController.__call__, analytic mode.
// in: q1, v1, q2, v2, reference rows (5n), lam, kd1, kd2, jet Ks, jet D (n each), ρ (size), P̄ (size),
// δ(t), δ(t + h), δ(t - h); h the fd step.
// out: u, q2d, dq2d, ddq2d, s1, s2, ks_hat, w, uk2, xik2 (n each), up1, xi1 (r1 each), up2, xi2 (2n each).
void fl_robust(void* hd, const double* in, double h, double* out) {
  Laws& L = *static_cast<Laws*>(hd);
  const int n = L.n, r1 = L.r1, sz = n + r1 + 2 * n;
  const double *q1 = in, *v1 = in + n, *q2 = in + 2 * n, *v2 = in + 3 * n, *R = in + 4 * n;
  const double *lam = in + 9 * n, *kd1 = lam + n, *kd2 = kd1 + n, *jKs = kd2 + n, *jD = jKs + n;
  const double *rho = jD + n, *pbar = rho + sz, *dd = pbar + sz, *tJm = dd + 3, *tKs = tJm + n;
  const double vflag = tKs[n];
  const double *rhok = rho, *rho1 = rho + n, *rhom = rho + n + r1;
  const double *ksbar = pbar, *pbar1 = pbar + n, *pbarm = pbar + n + r1;
  const double* rq = R;
  double *u = out, *q2d = out + n, *dq2d = out + 2 * n, *ddq2d = out + 3 * n, *s1o = out + 4 * n,
         *s2o = out + 5 * n, *kso = out + 6 * n, *wo = out + 7 * n, *uk2 = out + 8 * n, *xik2 = out + 9 * n,
         *up1o = out + 10 * n, *xi1o = up1o + r1, *up2 = xi1o + r1, *xi2 = up2 + 2 * n;

  std::vector<double> a1(n), j1(n);
  L.link_jet(q1, v1, q2, v2, jKs, jD, a1.data(), j1.data());
  std::vector<double> Y(n * r1), f[3], qt(n), vt(n), sq(n), sdq(n), sddq(n), up1(r1), s1(n), w(n), xi(r1), tau(n),
      ks(n);
  const double taus[3] = {0.0, h, -h};
  for (int s = 0; s < 3; ++s) {
    f[s].resize(2 * n);
    along(n, taus[s], q1, v1, a1.data(), j1.data(), qt.data(), vt.data());
    shift(n, R, taus[s], sq.data(), sdq.data(), sddq.data());
    row1(L, qt.data(), vt.data(), sq.data(), sdq.data(), sddq.data(), lam, kd1, rho1, pbar1, ksbar, rhok, dd[s],
         Y.data(), tau.data(), ks.data(), up1.data(), s1.data(), w.data(), xi.data());
    for (int i = 0; i < n; ++i) { f[s][i] = tau[i]; f[s][n + i] = ks[i]; }
    if (s == 0) {
      for (int i = 0; i < n; ++i) { s1o[i] = s1[i]; kso[i] = ks[i]; wo[i] = w[i]; }
      for (int k = 0; k < r1; ++k) { up1o[k] = up1[k]; xi1o[k] = xi[k]; }
    }
  }
  const double d = dd[0];
  for (int i = 0; i < n; ++i) {
    double F[2], dF[2], ddF[2];
    for (int c = 0; c < 2; ++c) {
      const int k = c * n + i;
      F[c] = f[0][k];
      dF[c] = (f[1][k] - f[2][k]) / (2 * h);
      ddF[c] = ((f[1][k] - 2 * f[0][k]) + f[2][k]) / std::pow(h, 2.0);
    }
    double m[3];
    motor_w(F[0], dF[0], ddF[0], F[1], dF[1], ddF[1], m);
    q2d[i] = rq[i] + m[0];
    dq2d[i] = R[n + i] + m[1];
    ddq2d[i] = R[2 * n + i] + m[2];
    const double vr2 = dq2d[i] + lam[i] * (q2d[i] - q2[i]);
    const double ar2 = ddq2d[i] + lam[i] * (dq2d[i] - v2[i]);
    const double s2 = vr2 - v2[i];
    xi2[i] = ar2 * s2;
    xi2[n + i] = vr2 * s2;
    for (int c = 0; c < 2; ++c) up2[c * n + i] = rhom[c * n + i] * xi2[c * n + i] / (std::fabs(xi2[c * n + i]) + d);
    const double pj = pbarm[i] + up2[i], pd = pbarm[n + i] + up2[n + i];
    xik2[i] = (q2d[i] - rq[i]) * s2;
    uk2[i] = rhok[i] * xik2[i] / (std::fabs(xik2[i]) + d);
    u[i] = ((pj * ar2 + pd * vr2) + (q2d[i] - rq[i]) * (ksbar[i] + uk2[i])) + kd2[i] * s2;
    s2o[i] = s2;
  }
  // the log: V (4.3.5) with the truth's Jm, Ks (vflag), the allowance Σ ρ|ξ|δ/(|ξ| + δ) per group, in order
  double* tail = xi2 + 2 * n;
  tail[0] = 0.0;
  if (vflag != 0.0) {
    double vs, ve;
    lyapunov_parts(L, q1, q2, rq, q2d, s1o, s2o, tJm, tKs, &vs, &ve);
    tail[0] = 0.5 * (vs + ve);
  }
  std::vector<double> xik1(n);
  for (int i = 0; i < n; ++i) xik1[i] = -wo[i] * s1o[i];
  const double* rhos[4] = {rho1, rhom, rhok, rhok};
  const double* xis[4] = {xi1o, xi2, xik1.data(), xik2};
  const int lens[4] = {r1, 2 * n, n, n};
  double allow = 0.0;
  for (int g = 0; g < 4; ++g) {
    double part = 0.0;
    for (int k = 0; k < lens[g]; ++k) {
      const double ax = std::fabs(xis[g][k]);
      const double term = rhos[g][k] * ax * d / (ax + d);
      part = (k == 0) ? term : part + term;
    }
    allow = (g == 0) ? part : allow + part;
  }
  tail[1] = allow;
}


// FlexibleHinf.torque (6.4.3) + (6.4.6)/(6.4.13) (flexarm::flexible_hinf, _hinf_steps.hpp).
// in: q1, v1, q2, v2 (n each; q1, v1 unread for motor feedback), reference rows (5n), K, Ge, Gv (n² each,
// row-major), Jm, Dm, Ks, D0, kp, ρ̄_J, ρ̄_D, ρ̄_K, φ (n each).
// flags: feedback 0 link / 1 motor, robust 0 none / 1 sign / 2 boundary, gravity 0 reference / 1 estimate.
// out: u, q2d, s_m, t_robust (n each).
void fl_hinf(void* hd, const double* in, int feedback, int robust, int gravity, double* out) {
  Laws& L = *static_cast<Laws*>(hd);
  const int n = L.n;
  const double *R = in + 4 * n, *K = in + 9 * n;
  flexarm::flexible_hinf(L.model, L.data, n, in, in + n, in + 2 * n, in + 3 * n, R, R + n, R + 2 * n, R + 3 * n,
                         R + 4 * n, K, K + n * n, K + 2 * n * n, K + 3 * n * n, feedback, robust, gravity, L.vq, L.vv,
                         L.va, out, out + n, out + 2 * n, out + 3 * n);
}

// RigidHinf.torque (6.2.12)/(6.3.12) + (6.2.19)/(6.3.19) (flexarm::rigid_hinf, _hinf_steps.hpp).
// in: q1, v1 (n each), reference q, q̇, q̈ (3n), K, Ge, Gv, J_add (n² each, row-major), D (n).
// measured: 1 evaluates M, C, G at (q1, q̇1) and D q̇1, 0 at (q1d, q̇1d) and D q̇1d. out: u, s (n each).
void fl_rigid(void* hd, const double* in, int measured, double* out) {
  Laws& L = *static_cast<Laws*>(hd);
  const int n = L.n;
  const double* K = in + 5 * n;
  flexarm::rigid_hinf(L.model, L.data, n, in, in + n, in + 2 * n, in + 3 * n, in + 4 * n, K, K + n * n,
                      K + 2 * n * n, K + 3 * n * n, K + 4 * n * n, measured != 0, L.vq, L.vv, out, out + n);
}

}  // extern "C"
