// Compiled kernels of flexarm's chapter-5 sliding observers and tracking laws, see _native.py.
//
// Two twins, each holding its own Pinocchio Model (rebuilt from flexarm.native.model_arrays, inertias set from
// the realised inertial vector π of a LinkModel) and Data:
//
// * Obs: one sample of SlidingObserver.update (the q1 interval means, x1(t), θ(t) at the 2m + 1 RK4
//   instants, m RK4 steps of the observer ODE (5.4.2) with Λ2 of (5.4.7), and the robust term t of
//   (5.5.7) when ρ is set), the same arithmetic in the same order as the Python path of
//   flexarm/observers/sliding.py and robust_sliding.py.
// * Links: θd of (5.3.1)/(5.4.8) at the law's link parameters and its two derivatives along the
//   model-predicted link motion (the Python path of flexarm/control/tracking.py, _Tracking), and the
//   whole sample of FullStateTracking (u of (5.3.5), V of (5.3.7)) and of ObserverTracking (the
//   observer's update, u of (5.4.14), the logged V̂, Y_d for the adaptive law) in one call.
//
// No matrix-vector product: the Coriolis terms are velocity products c(q, x) = C(q, x) x by a
// zero-gravity RNEA (C is the Christoffel form, so C(q, v) w is symmetric and bilinear in v, w), the
// squared norms numpy's pairwise summation ((x * x).sum() on the Python side). Compiled without FMA
// contraction the results are bitwise identical to the Python path. Plain C ABI (ctypes); every call
// passes one float64 workspace whose layout _native.py documents.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <type_traits>
#include <string>
#include <vector>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include "../_pinocchio_model.hpp"
#include "../_pinocchio_split.hpp"

namespace {
using namespace flexarm::split;
using Vec = Eigen::VectorXd;
// Pinocchio's algorithms take their vectors as Eigen::Ref<const VectorXd>: the instantiation libpinocchio_default
// ships, so the fallback calls below link to it instead of compiling their own (see control/_laws.cpp).
using CRef = Eigen::Ref<const Vec>;

// numpy's pairwise summation of a contiguous float64 run (add.reduce, PW_BLOCKSIZE 128)
double np_sum(const double* a, long n) {
  if (n < 8) {
    double res = 0.0;
    for (long i = 0; i < n; ++i) res += a[i];
    return res;
  }
  if (n <= 128) {
    double r[8];
    for (int k = 0; k < 8; ++k) r[k] = a[k];
    long i = 8;
    for (; i < n - (n % 8); i += 8)
      for (int k = 0; k < 8; ++k) r[k] += a[i + k];
    double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) res += a[i];
    return res;
  }
  long n2 = n / 2;
  n2 -= n2 % 8;
  return np_sum(a, n2) + np_sum(a + n2, n - n2);
}

// (x * x).sum() of numpy
double sqsum(const double* x, int n, std::vector<double>& tmp) {
  tmp.resize(n);
  for (int i = 0; i < n; ++i) tmp[i] = x[i] * x[i];
  return np_sum(tmp.data(), n);
}

// A Pinocchio model of the arm with its own Data, the inertias set from a realised π.
struct Arm {
  pinocchio::Model model;
  pinocchio::Data data;
  pinocchio::Motion gravity;
  int n = 0;
  Vec zero, q, v, a, out;
  // the split path: its own Data (the full algorithms above keep theirs), the configuration it holds
  pinocchio::Data sdata;
  pinocchio::Motion no_gravity = pinocchio::Motion::Zero();
  bool split = false, configured = false, articulated = false;
  Vec sq;

  // the model from flexarm.native.model_arrays (_pinocchio_model.hpp); false when it cannot be rebuilt
  bool load(const std::int64_t* ints, std::size_t n_ints, const double* reals, std::size_t n_reals, int nj) {
    if (!flexarm::build_model(ints, n_ints, reals, n_reals, model).empty()) return false;
    if (model.nq != nj || model.nv != nj || model.njoints != nj + 1) return false;
    data = pinocchio::Data(model);
    sdata = pinocchio::Data(model);
    gravity = model.gravity;
    n = nj;
    for (Vec* b : {&zero, &q, &v, &a, &out, &sq}) b->setZero(n);
    split = true;
    for (JointIndex j = 1; j < (JointIndex)model.njoints; ++j)
      if (!Split::covers(model.joints[j])) split = false;
    return true;
  }

  void set_inertial(const double* pi) {
    for (int j = 1; j < model.njoints; ++j) {
      Eigen::Map<const Eigen::Matrix<double, 10, 1>> p(pi + 10 * (j - 1));
      model.inertias[j] = pinocchio::Inertia::FromDynamicParameters(p);
    }
    articulated = false;  // the articulated inertias depend on the inertias (liMi does not)
  }

  // the joint transforms at qq, unless sdata holds this very configuration (bit for bit)
  FLEXARM_FLATTEN void configure(const double* qq) {
    if (configured && std::memcmp(sq.data(), qq, sizeof(double) * n) == 0) return;
    for (int i = 0; i < n; ++i) sq[i] = qq[i];
    for (JointIndex j = 1; j < (JointIndex)model.njoints; ++j)
      Split::run<ConfigStep>(model.joints[j], sdata.joints[j], model, sdata, sq);
    configured = true;
    articulated = false;
  }

  // ABA's q part at the configured q: Yaba[i] = I_i (its pass 1), then calc_aba and the parents' sums (pass 2)
  FLEXARM_FLATTEN void articulate() {
    if (articulated) return;
    for (JointIndex j = 1; j < (JointIndex)model.njoints; ++j) sdata.Yaba[j] = model.inertias[j].matrix();
    for (JointIndex j = (JointIndex)model.njoints - 1; j > 0; --j)
      Split::run<ArticulateStep>(model.joints[j], sdata.joints[j], model, sdata);
    articulated = true;
  }

  // pinocchio::rnea at the configured q (velocity v, acceleration a in this->v, this->a), with gravity g
  FLEXARM_FLATTEN void rnea_split(const pinocchio::Motion& g) {
    sdata.tau.setZero();
    sdata.v[0].setZero();
    sdata.a_gf[0] = -g;
    for (JointIndex j = 1; j < (JointIndex)model.njoints; ++j)
      Split::run<RneaVelocityStep>(model.joints[j], sdata.joints[j], model, sdata, v, a);
    typedef pinocchio::impl::RneaBackwardStep<double, 0, pinocchio::JointCollectionDefaultTpl> Pass2;
    for (JointIndex j = (JointIndex)model.njoints - 1; j > 0; --j)
      Split::run<Pass2>(model.joints[j], sdata.joints[j], model, sdata);
    sdata.tau.array() += model.armature.array() * a.array();
  }

  // pinocchio::aba at the configured q and articulated inertias (velocity v, torque a in this->v, this->a)
  FLEXARM_FLATTEN void aba_split() {
    sdata.v[0].setZero();
    sdata.a_gf[0] = -model.gravity;
    sdata.f[0].setZero();
    sdata.u = a;
    for (JointIndex j = 1; j < (JointIndex)model.njoints; ++j)
      Split::run<AbaVelocityStep1>(model.joints[j], sdata.joints[j], model, sdata, v);
    for (JointIndex j = (JointIndex)model.njoints - 1; j > 0; --j)
      Split::run<AbaVelocityStep2>(model.joints[j], sdata.joints[j], model, sdata);
    for (JointIndex j = 1; j < (JointIndex)model.njoints; ++j)
      Split::run<AbaVelocityStep3>(model.joints[j], sdata.joints[j], model, sdata);
  }

  // c(q, x) = C(q, x) x: RNEA(q, x, 0) with gravity off (LinkModel.velocity_product)
  void velocity_product(const double* qq, const double* x, double* res) {
    for (int i = 0; i < n; ++i) { q[i] = qq[i]; v[i] = x[i]; a[i] = 0.0; }
    if (split) {
      configure(qq);
      rnea_split(no_gravity);
      for (int i = 0; i < n; ++i) res[i] = sdata.tau[i];
      return;
    }
    model.gravity.setZero();
    pinocchio::rnea(model, data, CRef(q), CRef(v), CRef(zero));
    model.gravity = gravity;
    for (int i = 0; i < n; ++i) res[i] = data.tau[i];
  }

  // RNEA(q, x, acc) (ParameterizedDynamics.inverse)
  void inverse(const double* qq, const double* x, const double* acc, double* res) {
    for (int i = 0; i < n; ++i) { q[i] = qq[i]; v[i] = x[i]; a[i] = acc[i]; }
    if (split) {
      configure(qq);
      rnea_split(model.gravity);
      for (int i = 0; i < n; ++i) res[i] = sdata.tau[i];
      return;
    }
    pinocchio::rnea(model, data, CRef(q), CRef(v), CRef(a));
    for (int i = 0; i < n; ++i) res[i] = data.tau[i];
  }

  // ABA(q, x, tau) (ParameterizedDynamics.forward)
  void forward(const double* qq, const double* x, const double* tau, double* res) {
    for (int i = 0; i < n; ++i) { q[i] = qq[i]; v[i] = x[i]; a[i] = tau[i]; }
    if (split) {
      configure(qq);
      articulate();
      aba_split();
      for (int i = 0; i < n; ++i) res[i] = sdata.ddq[i];
      return;
    }
    pinocchio::aba(model, data, CRef(q), CRef(v), CRef(a));
    for (int i = 0; i < n; ++i) res[i] = data.ddq[i];
  }
};

// ------------------------------------------------------------------------------------------ observer
struct Obs {
  Arm arm;
  int n = 0, m = 0;
  double T = 0.0, h = 0.0;
  bool literal = false;  // layer_time = 0: w = Λ1 sgn(x̃1)
  Vec Ks, Jm, Dm, Q, L1, G1, G2, slope, D;
  std::vector<double> coef;  // (2m + 1) rows of (τ, τ², h00, h10, h01, h11)
  bool robust = false;
  double rho[4] = {0, 0, 0, 0}, lam = 0.0, t_layer = 0.0, layer_time = 0.0, last_zeta = 0.0;
  Vec xt, w, wv, cw, vel, tau, acc, f, X1, TH, k[10];
  std::vector<double> tmp;

  // (x̂̇1, x̂̇2) of (5.4.2), SlidingObserver.rhs
  void rhs(const double* x1, const double* th, const double* x1h, const double* x2h, double* d1, double* d2) {
    for (int i = 0; i < n; ++i) {
      xt[i] = x1[i] - x1h[i];
      w[i] = injection(xt[i], i);
      wv[i] = w[i] + x2h[i];
    }
    arm.velocity_product(x1, w.data(), cw.data());
    for (int i = 0; i < n; ++i) {
      tau[i] = (((th[i] - Ks[i] * x1[i]) + Q[i] * w[i]) - D[i] * wv[i]) + 0.25 * cw[i];
      vel[i] = x2h[i] + 0.5 * w[i];
    }
    arm.forward(x1, vel.data(), tau.data(), acc.data());
    for (int i = 0; i < n; ++i) d2[i] = G2[i] * xt[i] + acc[i];
    if (robust) {  // t of (5.5.7): ζ w / (‖w‖ + t_layer ζ τ_b), ζ of (5.5.6)
      const double vn = std::sqrt(sqsum(x2h, n, tmp));
      for (int i = 0; i < n; ++i) f[i] = Ks[i] * x1[i] - th[i];
      const double fn = std::sqrt(sqsum(f.data(), n, tmp));
      const double r0 = rho[0], r1 = rho[1], r2 = rho[2], r3 = rho[3];
      const double z = r3 * vn * vn + (r2 + 2 * r3 * lam) * vn + r1 * fn + r0 + r2 * lam + r3 * lam * lam;
      last_zeta = z;
      if (z != 0.0) {
        const double delta = t_layer * z * layer_time;
        const double den = std::sqrt(sqsum(w.data(), n, tmp)) + delta;
        for (int i = 0; i < n; ++i) d2[i] = d2[i] + (z * w[i]) / den;
      }
    }
    for (int i = 0; i < n; ++i) d1[i] = G1[i] * xt[i] + wv[i];
  }

  // x1 at the 2m + 1 instants from the quadratic (a, b, c), θ from the cubic Hermite of (q2, T q̇2)
  void inputs(const double* q20, const double* v20, const double* q21, const double* v21, const double* a,
              const double* b, const double* c) {
    const int J = 2 * m + 1;
    for (int j = 0; j < J; ++j) {
      const double* cf = coef.data() + 6 * j;
      for (int i = 0; i < n; ++i) {
        X1[j * n + i] = (a[i] + cf[0] * b[i]) + cf[1] * c[i];
        TH[j * n + i] = Ks[i] * ((((cf[2] * q20[i]) + (cf[3] * (T * v20[i]))) + (cf[4] * q21[i])) +
                                 (cf[5] * (T * v21[i])));
      }
    }
  }

  // w = Λ1 sgn(x̃1) or Λ1 sat(x̃1/φ) (SlidingObserver.injection)
  double injection(double x, int i) const {
    if (literal) return L1[i] * (x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : (x == 0.0 ? 0.0 : x)));
    return std::min(std::max(slope[i] * x, -L1[i]), L1[i]);
  }

  // One sample of SlidingObserver.update after the first, on the workspace W (12n + 1): prev (4n: q2, q̇2 of
  // the previous sample, the q1 means A1, A2; replaced by q21, v21, A2, A3), q21, v21, a2, u (the held
  // torque), tau_s (the filtered mean spring torque, read when given_tau_s), x1h, x2h (advanced in place),
  // q1c (written), ζ (the last one, robust only). Returns the number of rhs evaluations (4m).
  int update(double* W, int given_tau_s) {
    double *prev = W, *q21 = W + 4 * n, *v21 = W + 5 * n, *a2 = W + 6 * n, *u = W + 7 * n, *tau_s = W + 8 * n;
    double *x1h = W + 9 * n, *x2h = W + 10 * n, *q1c = W + 11 * n, *zeta = W + 12 * n;
    std::vector<double> buf(6 * n);
    double *q20 = buf.data(), *v20 = q20 + n, *A3 = v20 + n, *a = A3 + n, *b = a + n, *c = b + n;
    for (int i = 0; i < n; ++i) { q20[i] = prev[i]; v20[i] = prev[n + i]; }
    const double* A1 = prev + 2 * n;
    const double* A2 = prev + 3 * n;
    for (int i = 0; i < n; ++i) {
      const double avg = 0.5 * (q20[i] + q21[i]) + T * (v20[i] - v21[i]) / 12.0;
      const double ts = given_tau_s ? tau_s[i] : (u[i] - Jm[i] * a2[i]) - Dm[i] * (q21[i] - q20[i]) / T;
      A3[i] = avg - ts / Ks[i];
      c[i] = 0.5 * ((A3[i] - A2[i]) - (A2[i] - A1[i]));
      b[i] = (A3[i] - A2[i]) + 2.0 * c[i];
      a[i] = A3[i] + 0.5 * b[i] - c[i] / 3.0;
    }
    inputs(q20, v20, q21, v21, a, b, c);
    rk4(x1h, x2h);
    for (int i = 0; i < n; ++i) {
      q1c[i] = a[i];
      const double a2v = A2[i];
      prev[i] = q21[i];
      prev[n + i] = v21[i];
      prev[2 * n + i] = a2v;
      prev[3 * n + i] = A3[i];
    }
    if (robust) *zeta = last_zeta;
    return 4 * m;
  }

  // m classical RK4 steps of size h = T/m (SlidingObserver.update)
  void rk4(double* x1h, double* x2h) {
    double *y1 = k[8].data(), *y2 = k[9].data();
    for (int s = 0; s < m; ++s) {
      const int j = 2 * s;
      const double* X = X1.data();
      const double* H = TH.data();
      rhs(X + j * n, H + j * n, x1h, x2h, k[0].data(), k[1].data());
      for (int i = 0; i < n; ++i) { y1[i] = x1h[i] + 0.5 * h * k[0][i]; y2[i] = x2h[i] + 0.5 * h * k[1][i]; }
      rhs(X + (j + 1) * n, H + (j + 1) * n, y1, y2, k[2].data(), k[3].data());
      for (int i = 0; i < n; ++i) { y1[i] = x1h[i] + 0.5 * h * k[2][i]; y2[i] = x2h[i] + 0.5 * h * k[3][i]; }
      rhs(X + (j + 1) * n, H + (j + 1) * n, y1, y2, k[4].data(), k[5].data());
      for (int i = 0; i < n; ++i) { y1[i] = x1h[i] + h * k[4][i]; y2[i] = x2h[i] + h * k[5][i]; }
      rhs(X + (j + 2) * n, H + (j + 2) * n, y1, y2, k[6].data(), k[7].data());
      const double h6 = h / 6;
      for (int i = 0; i < n; ++i) {
        x1h[i] = x1h[i] + h6 * (((k[0][i] + 2 * k[2][i]) + 2 * k[4][i]) + k[6][i]);
        x2h[i] = x2h[i] + h6 * (((k[1][i] + 2 * k[3][i]) + 2 * k[5][i]) + k[7][i]);
      }
    }
  }
};

// ------------------------------------------------------------------------------------- tracking laws
struct Links {
  Arm arm;
  int n = 0, r = 0;
  Vec Ks, K1, K2, D;
  std::vector<int> columns;  // the base regressor's columns of the full one
  SlotineLi slotine_li;      // Y_d split at q1 (when the arm's joints are covered)
  double c[13] = {0};  // hj, 2 hj, h, 2 h, h², then (τ, τ²/2, τ³/6, τ⁴/24) for τ = +h and τ = -h
  Vec e, qrd, qrdd, s, vm, vd, ri, cv, a1, j1, ap, am, f0, fp, fm, rq, rdq, rddq, tau, qq, vv, cc;
  // the laws' constant factors (fsl_set_gains): full state (Jm/Ks, Dm/Ks, K4/Ks, Jm/Ks²); observer law
  // (Dm/Ks, K3, K4, κ Jm, (1 - κ) Jm/Ks, Dm + K4)
  Vec g[6];
  bool feedforward = false;  // κ != 1
  std::vector<double> tmp, tmp2;

  // θd at (q1, v1) for the reference rows (rq, rdq, rddq) (_Tracking._theta_rows): M q̈r + C(q1, q̇1) q̇r + G
  // + D q̇r as RNEA(q1, (q̇1 + q̇r)/2, q̈r) - c(q1, (q̇1 - q̇r)/2), then + Ks q1d - K2 s
  void theta(const double* Rq, const double* Rdq, const double* Rddq, const double* q1, const double* v1,
             double* th) {
    for (int i = 0; i < n; ++i) {
      e[i] = q1[i] - Rq[i];
      qrd[i] = Rdq[i] - K1[i] * e[i];
      qrdd[i] = Rddq[i] - K1[i] * (v1[i] - Rdq[i]);
      s[i] = v1[i] - qrd[i];
      vm[i] = 0.5 * (v1[i] + qrd[i]);
      vd[i] = 0.5 * (v1[i] - qrd[i]);
    }
    arm.inverse(q1, vm.data(), qrdd.data(), ri.data());
    arm.velocity_product(q1, vd.data(), cv.data());
    for (int i = 0; i < n; ++i) th[i] = (((ri[i] - cv[i]) + D[i] * qrd[i]) + Ks[i] * Rq[i]) - K2[i] * s[i];
  }

  // q̈1 = ABA(q, v, Ks (x - q) - D v)
  void acc(const double* q, const double* v, const double* x, double* out) {
    for (int i = 0; i < n; ++i) tau[i] = Ks[i] * (x[i] - q[i]) - D[i] * v[i];
    arm.forward(q, v, tau.data(), out);
  }

  // _Tracking._theta_all: R (5n: q1d and its four derivatives) and (q1, v1, q2, v2) in; out (5n) θd, θ̇d, θ̈d,
  // s, e; M (n², row-major, both triangles) when M; Y_d (n × (r + n), row-major: the base regressor's
  // Slotine-Li form at (q1, q̇1, q̇r, q̈r), then diag(q̇r)) when Y.
  void derivs(const double* R, const double* q1, const double* v1, const double* q2, const double* v2, double* out,
              double* M, double* Y) {
    const double *Rq = R, *Rdq = R + n, *Rddq = R + 2 * n, *R3 = R + 3 * n, *R4 = R + 4 * n;
    double *th = out, *dth = out + n, *ddth = out + 2 * n, *so = out + 3 * n, *eo = out + 4 * n;
    theta(Rq, Rdq, Rddq, q1, v1, f0.data());
    for (int i = 0; i < n; ++i) { so[i] = s[i]; eo[i] = e[i]; }
    if (Y) {  // Y_d = Y(q, (q̇1 + q̇r)/2, q̈r) - Y₀(q, (q̇1 - q̇r)/2, 0) (Y₀ gravity off), base columns, diag(q̇r)
      pinocchio::Data& data = arm.data;
      Vec& q = arm.q;
      Vec& v = arm.v;
      for (int i = 0; i < n; ++i) { q[i] = q1[i]; v[i] = vm[i]; }
      const int rn = r + n;
      if (arm.split) {
        slotine_li.compute(arm.model, q, v, qrdd, vd, arm.zero, Y, rn);
      } else {
        Eigen::MatrixXd Yp = flexarm::joint_torque_regressor(arm.model, data, q, v, qrdd);
        for (int i = 0; i < n; ++i) v[i] = vd[i];
        arm.model.gravity.setZero();
        const Eigen::MatrixXd& Ym = flexarm::joint_torque_regressor(arm.model, data, q, v, arm.zero);
        arm.model.gravity = arm.gravity;
        for (int i = 0; i < n; ++i)
          for (int k = 0; k < r; ++k) {
            const int col = columns[k];
            Y[i * rn + k] = Yp(i, col) - Ym(i, col);
          }
      }
      for (int i = 0; i < n; ++i)
        for (int k = 0; k < n; ++k) Y[i * rn + r + k] = i == k ? qrd[i] : 0.0;
    }
    // link jet: q̈1 and, by a central difference of step hj along (q̇1, q̈1, q̇2), q⃛1
    acc(q1, v1, q2, a1.data());
    const double hj = c[0];
    for (int i = 0; i < n; ++i) { qq[i] = q1[i] + hj * v1[i]; vv[i] = v1[i] + hj * a1[i]; cc[i] = q2[i] + hj * v2[i]; }
    acc(qq.data(), vv.data(), cc.data(), ap.data());
    for (int i = 0; i < n; ++i) { qq[i] = q1[i] - hj * v1[i]; vv[i] = v1[i] - hj * a1[i]; cc[i] = q2[i] - hj * v2[i]; }
    acc(qq.data(), vv.data(), cc.data(), am.data());
    for (int i = 0; i < n; ++i) j1[i] = (ap[i] - am[i]) / c[1];
    // θd at τ = ±h along q1(τ) = q1 + τ q̇1 + τ²/2 q̈1 + τ³/6 q⃛1 with the reference's Taylor values at t + τ
    for (int sg = 0; sg < 2; ++sg) {
      const double* k = c + 5 + 4 * sg;  // τ, τ²/2, τ³/6, τ⁴/24
      double* f = sg == 0 ? fp.data() : fm.data();
      for (int i = 0; i < n; ++i) {
        qq[i] = ((q1[i] + k[0] * v1[i]) + k[1] * a1[i]) + k[2] * j1[i];
        vv[i] = (v1[i] + k[0] * a1[i]) + k[1] * j1[i];
        rq[i] = (((Rq[i] + k[0] * Rdq[i]) + k[1] * Rddq[i]) + k[2] * R3[i]) + k[3] * R4[i];
        rdq[i] = ((Rdq[i] + k[0] * Rddq[i]) + k[1] * R3[i]) + k[2] * R4[i];
        rddq[i] = (Rddq[i] + k[0] * R3[i]) + k[1] * R4[i];
      }
      theta(rq.data(), rdq.data(), rddq.data(), qq.data(), vv.data(), f);
    }
    for (int i = 0; i < n; ++i) {
      th[i] = f0[i];
      dth[i] = (fp[i] - fm[i]) / c[3];
      ddth[i] = ((fp[i] - 2 * f0[i]) + fm[i]) / c[4];
    }
    if (M) {
      Vec& q = arm.q;
      for (int i = 0; i < n; ++i) q[i] = q1[i];
      pinocchio::crba(arm.model, arm.data, CRef(q));
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) M[i * n + j] = i <= j ? arm.data.M(i, j) : arm.data.M(j, i);
    }
  }

  // xᵀ M x as numpy's ((M * x).sum(axis=-1) * x).sum() (M row-major)
  double quad(const double* M, const double* x) {
    tmp.resize(n);
    tmp2.resize(n);
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) tmp[j] = M[i * n + j] * x[j];
      tmp2[i] = np_sum(tmp.data(), n) * x[i];
    }
    return np_sum(tmp2.data(), n);
  }

  // (x * (k * x)).sum() of numpy
  double weighted(const double* x, const double* k, const double* y) {
    tmp.resize(n);
    for (int i = 0; i < n; ++i) tmp[i] = x[i] * (k[i] * y[i]);
    return np_sum(tmp.data(), n);
  }

  // --- adaptive step (5.5.10): AdaptiveObserverTracking's constants (fsl_set_adaptive) and scratch
  int na = 0;  // adapted coordinates: σ̂ (with the basis B, P̂ = B σ̂) or P̂ itself (a = r + n)
  bool basis = false, surface = false, on_surface = false;
  double adapt_T = 0.0, prediction = 0.0;
  std::vector<double> B, gam, c_lo, c_hi, phi, Kpinv, pi0, Kpi0, sw, g1, gsig, dpi, pi_new;

  // numpy's maximum and minimum of two float64 (a NaN in either propagates)
  static double np_maximum(double x, double y) { return (x >= y || std::isnan(x)) ? x : y; }
  static double np_minimum(double x, double y) { return (x <= y || std::isnan(x)) ? x : y; }
};

}  // namespace

extern "C" {

int fso_abi_version() { return 6; }

// coef: (2m + 1, 6) rows (τ, τ², h00, h10, h01, h11) of the RK4 instants (the Python path's table)
void* fso_create(const std::int64_t* ints, std::size_t n_ints, const double* reals, std::size_t n_reals, int n,
                 int m, double T, int literal, const double* Ks, const double* Jm, const double* Dm, const double* Q,
                 const double* L1, const double* G1, const double* G2, const double* slope, const double* coef) {
  try {
    Obs* o = new Obs();
    if (!o->arm.load(ints, n_ints, reals, n_reals, n)) { delete o; return nullptr; }
    o->n = n; o->m = m; o->T = T; o->h = T / m; o->literal = literal != 0;
    o->Ks = Eigen::Map<const Vec>(Ks, n); o->Jm = Eigen::Map<const Vec>(Jm, n);
    o->Dm = Eigen::Map<const Vec>(Dm, n); o->Q = Eigen::Map<const Vec>(Q, n);
    o->L1 = Eigen::Map<const Vec>(L1, n); o->G1 = Eigen::Map<const Vec>(G1, n);
    o->G2 = Eigen::Map<const Vec>(G2, n);
    o->slope = Eigen::Map<const Vec>(slope, n);
    o->D = Vec::Zero(n);
    o->coef.assign(coef, coef + 6 * (2 * m + 1));
    for (Vec* b : {&o->xt, &o->w, &o->wv, &o->cw, &o->vel, &o->tau, &o->acc, &o->f}) b->setZero(n);
    for (Vec& b : o->k) b.setZero(n);
    o->X1.setZero((2 * m + 1) * n);
    o->TH.setZero((2 * m + 1) * n);
    return o;
  } catch (...) {
    return nullptr;
  }
}

void fso_destroy(void* h) { delete static_cast<Obs*>(h); }

// the realised inertial vector π (10 per body) and the link dampings D (n,)
void fso_set_links(void* h, const double* pi, const double* D) {
  Obs* o = static_cast<Obs*>(h);
  o->arm.set_inertial(pi);
  for (int i = 0; i < o->n; ++i) o->D[i] = D[i];
}

// the robust term of (5.5.7): on with any ρ != 0 (else off, as RobustSlidingObserver's _no_rho)
void fso_set_robust(void* h, const double* rho, double lam, double t_layer, double layer_time) {
  Obs* o = static_cast<Obs*>(h);
  o->robust = false;
  for (int i = 0; i < 4; ++i) { o->rho[i] = rho[i]; if (rho[i] != 0.0) o->robust = true; }
  o->lam = lam; o->t_layer = t_layer; o->layer_time = layer_time;
}

// One sample of SlidingObserver.update after the first (Obs::update, workspace W of 12n + 1).
int fso_update(void* h, double* W, int given_tau_s) { return static_cast<Obs*>(h)->update(W, given_tau_s); }

// one rhs evaluation (x̂̇1, x̂̇2) of (5.4.2) on W (6n): x1, θ, x̂1, x̂2 in, x̂̇1, x̂̇2 out (for the tests)
void fso_rhs(void* h, double* W) {
  Obs* o = static_cast<Obs*>(h);
  const int n = o->n;
  o->rhs(W, W + n, W + 2 * n, W + 3 * n, W + 4 * n, W + 5 * n);
}

// 1 when the observer's Arm runs ABA and RNEA split at the configuration (every joint 1-DOF revolute or
// prismatic), 0 when it calls pinocchio::aba / rnea (for the tests: both give the same bits)
int fso_split(void* h) { return static_cast<Obs*>(h)->arm.split ? 1 : 0; }

// ------------------------------------------------------------------------------------- tracking laws
// columns (r,): the base regressor's columns of Pinocchio's joint torque regressor
void* fsl_create(const std::int64_t* ints, std::size_t n_ints, const double* reals, std::size_t n_reals, int n,
                 const double* Ks, const double* K1, const double* K2, const double* consts, int r,
                 const std::int64_t* columns) {
  try {
    Links* l = new Links();
    if (!l->arm.load(ints, n_ints, reals, n_reals, n)) { delete l; return nullptr; }
    l->n = n;
    l->r = r;
    l->Ks = Eigen::Map<const Vec>(Ks, n); l->K1 = Eigen::Map<const Vec>(K1, n); l->K2 = Eigen::Map<const Vec>(K2, n);
    l->D = Vec::Zero(n);
    for (int i = 0; i < 13; ++i) l->c[i] = consts[i];
    for (int i = 0; i < r; ++i) {
      if (columns[i] < 0 || columns[i] >= 10 * n) { delete l; return nullptr; }
      l->columns.push_back(static_cast<int>(columns[i]));
    }
    if (l->arm.split) l->slotine_li.setup(l->arm.model, std::vector<long>(columns, columns + r));
    for (Vec* b : {&l->e, &l->qrd, &l->qrdd, &l->s, &l->vm, &l->vd, &l->ri, &l->cv, &l->a1, &l->j1, &l->ap,
                   &l->am, &l->f0, &l->fp, &l->fm, &l->rq, &l->rdq, &l->rddq, &l->tau, &l->qq, &l->vv, &l->cc})
      b->setZero(n);
    return l;
  } catch (...) {
    return nullptr;
  }
}

void fsl_destroy(void* h) { delete static_cast<Links*>(h); }

void fsl_set_links(void* h, const double* pi, const double* D) {
  Links* l = static_cast<Links*>(h);
  l->arm.set_inertial(pi);
  for (int i = 0; i < l->n; ++i) l->D[i] = D[i];
}

// _Tracking._theta_all on the workspace W: in R (5n), q1, v1, q2, v2 (4n); out θd, θ̇d, θ̈d, s, e (5n), M (n²;
// when want & 1) and Y_d (n (r + n); when want & 2), see Links::derivs.
void fsl_theta_derivatives(void* h, double* W, int want) {
  Links* l = static_cast<Links*>(h);
  const int n = l->n;
  double* M = W + 14 * n;
  l->derivs(W, W + 5 * n, W + 6 * n, W + 7 * n, W + 8 * n, W + 9 * n, (want & 1) ? M : nullptr,
            (want & 2) ? M + n * n : nullptr);
}

// the laws' constant factors G (6, n), see Links::g; feedforward: κ != 1 (observer law)
void fsl_set_gains(void* h, const double* G, int feedforward) {
  Links* l = static_cast<Links*>(h);
  for (int k = 0; k < 6; ++k) l->g[k] = Eigen::Map<const Vec>(G + k * l->n, l->n);
  l->feedforward = feedforward != 0;
}

// One sample of FullStateTracking (5.3.1), (5.3.5), (5.3.7) on W: in R (5n), q1, v1, q2, v2 (4n); out u, θd,
// e_kθ (3n), V (1); scratch θd's five rows (5n) and M (n²).
void fsl_full_state(void* h, double* W) {
  Links* l = static_cast<Links*>(h);
  const int n = l->n;
  const double *q2 = W + 7 * n, *v2 = W + 8 * n, *Rq = W;
  double *u = W + 9 * n, *th_o = W + 10 * n, *ek = W + 11 * n, *V = W + 12 * n, *D5 = W + 12 * n + 1;
  double* M = D5 + 5 * n;
  l->derivs(W, W + 5 * n, W + 6 * n, q2, v2, D5, M, nullptr);
  const double *th = D5, *dth = D5 + n, *ddth = D5 + 2 * n, *s = D5 + 3 * n, *e = D5 + 4 * n;
  const Vec &Ks = l->Ks, &K1 = l->K1, &JmKs = l->g[0], &DmKs = l->g[1], &K4Ks = l->g[2], &JmKs2 = l->g[3];
  std::vector<double> buf(2 * n);
  double *sth = buf.data(), *d = sth + n;
  for (int i = 0; i < n; ++i) {
    const double theta = Ks[i] * q2[i], dtheta = Ks[i] * v2[i];
    const double e_th = theta - th[i];
    const double qtd = dth[i] - K1[i] * e_th;
    const double qtdd = ddth[i] - K1[i] * (dtheta - dth[i]);
    sth[i] = dtheta - qtd;
    u[i] = ((JmKs[i] * qtdd + DmKs[i] * qtd) - K4Ks[i] * sth[i]) + (th[i] - Ks[i] * Rq[i]);
    ek[i] = e_th / Ks[i];
    d[i] = e[i] - ek[i];
  }
  for (int i = 0; i < n; ++i) th_o[i] = th[i];
  *V = 0.5 * ((l->quad(M, s) + l->weighted(sth, JmKs2.data(), sth)) + l->weighted(d, Ks.data(), d));
}

// One sample of ObserverTracking ((5.4.2), (5.4.8), (5.4.14), the logged V̂) on W: the observer's workspace
// (12n + 1, Obs::update: memory and motor sample in, updated memory, q1c, ζ out), then R (5n) in, then out
// u, θd, e_kθ, s, w (5n), V (1), Y_d (n (r + n), when want_Y); scratch θd's rows (5n), M (n²). Returns the
// observer's rhs evaluations, or -1 when an entry of u is not finite. With a finite u and kept non-null, the
// first 22n + 2 entries of W (memory, sample, q1c, ζ, R and the outputs up to V) are copied to kept: the copy
// the caller keeps from sample to sample (W itself is left as the sample wrote it either way).
int fsl_observer_law(void* hl, void* ho, double* W, int given_tau_s, int want_Y, double* kept) {
  Links* l = static_cast<Links*>(hl);
  Obs* o = static_cast<Obs*>(ho);
  const int n = l->n;
  const int count = o->update(W, given_tau_s);
  const double *q2 = W + 4 * n, *v2 = W + 5 * n, *a2 = W + 6 * n, *x1h = W + 9 * n, *x2h = W + 10 * n;
  const double* q1c = W + 11 * n;
  double* R = W + 12 * n + 1;
  double *u = R + 5 * n, *th_o = u + n, *ek = th_o + n, *s_o = ek + n, *w = s_o + n, *V = w + n, *Y = V + 1;
  double* D5 = Y + n * (l->r + n);
  double* M = D5 + 5 * n;
  l->derivs(R, x1h, x2h, q2, v2, D5, M, want_Y ? Y : nullptr);
  const double *th = D5, *dth = D5 + n, *ddth = D5 + 2 * n, *s = D5 + 3 * n, *e = D5 + 4 * n;
  const Vec &Ks = l->Ks, &DmKs = l->g[0], &K3 = l->g[1], &K4 = l->g[2], &kJm = l->g[3], &ffJm = l->g[4],
            &DmK4 = l->g[5];
  std::vector<double> d(n);
  for (int i = 0; i < n; ++i) {
    ek[i] = q2[i] - th[i] / Ks[i];
    const double dek = v2[i] - dth[i] / Ks[i];
    double ui = ((((th[i] - Ks[i] * R[i]) + DmKs[i] * dth[i]) - K3[i] * ek[i]) - K4[i] * dek) + kJm[i] * a2[i];
    if (l->feedforward) ui = ui + ffJm[i] * ddth[i];
    u[i] = ui;
    w[i] = o->injection(q1c[i] - x1h[i], i);
    d[i] = e[i] - ek[i];
    th_o[i] = th[i];
    s_o[i] = s[i];
  }
  *V = 0.5 * (((l->quad(M, s) + l->quad(M, w)) + l->weighted(ek, DmK4.data(), ek)) + l->weighted(d.data(), Ks.data(), d.data()));
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(u[i])) return -1;
  if (kept != nullptr) std::memcpy(kept, W, sizeof(double) * static_cast<std::size_t>(22 * n + 2));
  return count;
}

// --- adaptive step (5.5.10)
// AdaptiveObserverTracking's adaptive step, compiled into its sample (fsl_adaptive_law). a: the adapted
// coordinates, σ̂ with the basis B ((r + n, a) row-major, P̂ = B σ̂) or P̂ itself when B is null (a = r + n);
// gamma, lo, hi (a,): Γ and the clip box of (5.5.10); T [s]; phi (n,): the observer's boundary layer
// φ = Λ1 τ_b [rad]; surface: ŝ_q + w drives the step; on_surface: hold it while the observer is off its
// sliding surface; prediction: c of the composite term + c w; Kpinv (10n, r) row-major, pi0 (10n,), Kpi0 (r,):
// the realisation π = π0 + K⁺(π_b - K π0) of LinkModel.set.
void fsl_set_adaptive(void* h, int a, const double* B, const double* gamma, const double* lo, const double* hi,
                      double T, const double* phi, int surface, int on_surface, double prediction,
                      const double* Kpinv, const double* pi0, const double* Kpi0) {
  Links* l = static_cast<Links*>(h);
  const int n = l->n, r = l->r, rn = r + n;
  l->na = a;
  l->basis = B != nullptr;
  if (l->basis) l->B.assign(B, B + rn * a); else l->B.clear();
  l->gam.assign(gamma, gamma + a);
  l->c_lo.assign(lo, lo + a);
  l->c_hi.assign(hi, hi + a);
  l->adapt_T = T;
  l->phi.assign(phi, phi + n);
  l->surface = surface != 0;
  l->on_surface = on_surface != 0;
  l->prediction = prediction;
  l->Kpinv.assign(Kpinv, Kpinv + 10 * n * r);
  l->pi0.assign(pi0, pi0 + 10 * n);
  l->Kpi0.assign(Kpi0, Kpi0 + r);
  l->sw.assign(n, 0.0);
  l->g1.assign(rn, 0.0);
  l->gsig.assign(a, 0.0);
  l->dpi.assign(r, 0.0);
  l->pi_new.assign(10 * n, 0.0);
}

// One sample of AdaptiveObserverTracking: fsl_observer_law with Y_d on W, then the step of (5.5.10) as
// AdaptiveObserverTracking._adapt (the same operations in the same order; the sums left to right, as
// flexarm._ordered's dot_cols / dot_rows) on the block A = W + 27n + 2 + n (r + n) + n²: in ĉ (a: σ̂ or P̂)
// and P̂ (r + n) of this sample, replaced by the next sample's; out ĉ̇ (a), P̂̇ (r + n) and a status (0: stepped;
// 1: held, the observer off its sliding surface; 2: stepped to a non-finite P̂, not realised). After a finite
// step the twin's inertias and D are those of the new P̂ (π realised as LinkModel.set does, fsl_set_links), for
// the next sample. Returns the observer's rhs evaluations, or -1 for a non-finite torque (then no step is taken
// and nothing is copied to kept; see fsl_observer_law).
int fsl_adaptive_law(void* hl, void* ho, double* W, int given_tau_s, double* kept) {
  Links* l = static_cast<Links*>(hl);
  const int n = l->n, r = l->r, rn = r + n, a = l->na;
  const int count = fsl_observer_law(hl, ho, W, given_tau_s, 1, kept);
  if (count < 0) return count;
  const double *x1h = W + 9 * n, *q1c = W + 11 * n;
  const double* out = W + 17 * n + 1;  // u, θd, e_kθ, ŝ_q, w (n each), V, Y_d
  const double *s = out + 3 * n, *w = out + 4 * n, *Y = out + 5 * n + 1;
  double* A = W + 27 * n + 2 + n * rn + n * n;
  double *c = A, *P = A + a, *dc = P + rn, *dP = dc + a, *status = dP + rn;
  double* sw = l->sw.data();
  for (int i = 0; i < n; ++i) {  // the velocity error that drives the step
    double x = s[i];
    if (l->surface) x = x + w[i];  // x2 = x̂2 + w on the sliding surface (Remark 5.4.1)
    if (l->prediction != 0.0) x = x + l->prediction * w[i];
    sw[i] = x;
  }
  bool off = false;
  if (l->on_surface)
    for (int i = 0; i < n; ++i)
      if (std::fabs(q1c[i] - x1h[i]) >= l->phi[i]) off = true;
  if (off) {  // off the surface ŝ_q is no estimate of s_q: hold P̂ (zero rate), the inertias stay
    for (int j = 0; j < a; ++j) dc[j] = 0.0;
    for (int k = 0; k < rn; ++k) dP[k] = 0.0;
    *status = 1.0;
    return count;
  }
  double* g1 = l->g1.data();  // Y_dᵀ ŝ, each column summed top to bottom (dot_cols)
  for (int k = 0; k < rn; ++k) {
    double x = Y[k] * sw[0];
    for (int i = 1; i < n; ++i) x = x + Y[i * rn + k] * sw[i];
    g1[k] = x;
  }
  const double* g = g1;
  const double* B = l->B.data();
  if (l->basis) {  // Bᵀ (Y_dᵀ ŝ) (dot_cols)
    double* gb = l->gsig.data();
    for (int j = 0; j < a; ++j) {
      double x = B[j] * g1[0];
      for (int k = 1; k < rn; ++k) x = x + B[k * a + j] * g1[k];
      gb[j] = x;
    }
    g = gb;
  }
  const double T = l->adapt_T;
  for (int j = 0; j < a; ++j) {  // (5.5.10), clipped to the box
    const double cn = Links::np_minimum(Links::np_maximum(c[j] + T * (-l->gam[j] * g[j]), l->c_lo[j]), l->c_hi[j]);
    dc[j] = (cn - c[j]) / T;
    c[j] = cn;
  }
  bool finite = true;
  for (int k = 0; k < rn; ++k) {  // P̂ = B σ̂, each row summed left to right (dot_rows)
    double x;
    if (l->basis) {
      const double* Bk = B + k * a;
      x = Bk[0] * c[0];
      for (int j = 1; j < a; ++j) x = x + Bk[j] * c[j];
    } else {
      x = c[k];
    }
    dP[k] = (x - P[k]) / T;
    P[k] = x;
    if (!std::isfinite(x)) finite = false;
  }
  if (!finite) {  // (the law's next sample reports it through LinkModel.set, as the Python path does)
    *status = 2.0;
    return count;
  }
  double* d = l->dpi.data();  // π = π0 + K⁺(π_b - K π0), each row summed left to right (dot_rows)
  for (int k = 0; k < r; ++k) d[k] = P[k] - l->Kpi0[k];
  double* pi = l->pi_new.data();
  for (int j = 0; j < 10 * n; ++j) {
    const double* Kj = l->Kpinv.data() + static_cast<std::size_t>(j) * r;
    double x = Kj[0] * d[0];
    for (int k = 1; k < r; ++k) x = x + Kj[k] * d[k];
    pi[j] = l->pi0[j] + x;
  }
  fsl_set_links(hl, pi, P + r);
  *status = 0.0;
  return count;
}
}
