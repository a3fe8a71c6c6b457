// Compiled plant step of flexarm's flexible-joint model (Spong's reduced model), see _native.py.
//
// Same arithmetic, in the same order, as FlexibleJointArm.vector_field + flexarm.sim.loop.rk4 (the
// Python reference path): results are bitwise identical when compiled without FMA contraction.
// Plain C ABI (loaded with ctypes): no Python headers or pybind11 needed.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <new>
#include <string>
#include <vector>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>

#include "../_pinocchio_model.hpp"
#include "../_hinf_steps.hpp"

namespace {
using Vec = Eigen::VectorXd;
// Pinocchio's algorithms take their vectors as Eigen::Ref<const VectorXd>: that is the instantiation
// libpinocchio_default ships (declared extern with PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION), so this file
// links to it instead of compiling its own (aba called with a VectorXd would instantiate aba<VectorXd>).
using CRef = Eigen::Ref<const Vec>;

struct Plant {
  pinocchio::Model model;
  pinocchio::Data data;
  int n = 0;
  Vec Ks, D, Dm, invJm, q, v, tau, spring, k1, k2, k3, k4, xs;
  // a run bound by fj_bind: states X (rows, 4n) and torques U (rows, n), row-major, owned by the caller
  double* X = nullptr;
  double* U = nullptr;
  long rows = 0;
  double h = 0.0, bound = 0.0;
  std::int64_t m = 0;
  // a compiled law bound by fj_set_law (kind 0: none) and the reference rows it reads (q1d, dq1d,
  // ddq1d: (rows, n) each, row-major, owned by the caller)
  int law = 0, qoff = 0;
  Vec g1, g2, g3, g4, lq, lv, la, lu, lt;
  Eigen::MatrixXd dG;
  pinocchio::Data law_data;
  const double *Rq = nullptr, *Rdq = nullptr, *Rddq = nullptr;
  // kinds 4 and 5 (fj_set_hinf_law): their constants (see there), options, the reference's third and fourth
  // derivatives (rows, n each) and the rows of what they log (rows, n each; owned by the caller)
  std::vector<double> hinf;
  int opt[3] = {0, 0, 0};
  const double *R3 = nullptr, *R4 = nullptr;
  double* S[3] = {nullptr, nullptr, nullptr};
  Vec la2;

  // The compiled laws, each the same operations in the same order as its Python __call__ (bit-identical):
  //  1 MotorPD:      u = kp (q1d - q2) + kv (dq1d - v2)
  //  2 PDGravity:    u = ((kp (q1d - q2) + kv (dq1d - v2)) + c1 G(q1d)) + c2 (dG/dq(q1d) dq1d),
  //                  the mat-vec summed column by column, left to right (numpy's cumsum order)
  //  3 RigidComputedTorque: a = (ddq1d - kv (v - dq1d)) - kp (q - q1d),
  //                  u = (RNEA(q, v, a) + Jm a) + (D + Dm) v, (q, v) = (q2, v2) or (q1, v1)
  //  4 RigidHinf / RigidH2: flexarm::rigid_hinf (_hinf_steps.hpp) on (q1, v1), s logged
  //  5 FlexibleHinf: flexarm::flexible_hinf (_hinf_steps.hpp) on (q1, v1, q2, v2), q2d, s_m, t_robust logged
  void control(long k, const double* x, double* u) {
    const double* q1d = Rq + k * n;
    const double* dq1d = Rdq + k * n;
    if (law == 1) {
      for (int i = 0; i < n; ++i) u[i] = g1[i] * (q1d[i] - x[2 * n + i]) + g2[i] * (dq1d[i] - x[3 * n + i]);
    } else if (law == 2) {
      for (int i = 0; i < n; ++i) lq[i] = q1d[i];
      pinocchio::computeGeneralizedGravityDerivatives(model, law_data, lq, dG);
      const Vec& G = law_data.g;
      for (int i = 0; i < n; ++i) lt[i] = dG(i, 0) * dq1d[0];
      for (int j = 1; j < n; ++j)
        for (int i = 0; i < n; ++i) lt[i] = lt[i] + dG(i, j) * dq1d[j];
      for (int i = 0; i < n; ++i)
        u[i] = ((g1[i] * (q1d[i] - x[2 * n + i]) + g2[i] * (dq1d[i] - x[3 * n + i])) + g3[i] * G[i]) + g4[i] * lt[i];
    } else if (law == 4) {
      const double* H = hinf.data();
      const std::size_t nn = static_cast<std::size_t>(n) * n;
      flexarm::rigid_hinf(model, law_data, n, x, x + n, q1d, dq1d, Rddq + k * n, H, H + nn, H + 2 * nn, H + 3 * nn,
                          H + 4 * nn, opt[0] != 0, lq, lv, u, S[0] + k * n);
    } else if (law == 5) {
      const double* H = hinf.data();
      const std::size_t nn = static_cast<std::size_t>(n) * n;
      flexarm::flexible_hinf(model, law_data, n, x, x + n, x + 2 * n, x + 3 * n, q1d, dq1d, Rddq + k * n, R3 + k * n,
                             R4 + k * n, H, H + nn, H + 2 * nn, H + 3 * nn, opt[0], opt[1], opt[2], lq, lv, la2, u,
                             S[0] + k * n, S[1] + k * n, S[2] + k * n);
    } else {  // law == 3
      const double* ddq1d = Rddq + k * n;
      for (int i = 0; i < n; ++i) {
        lq[i] = x[qoff + i];
        lv[i] = x[qoff + n + i];
        la[i] = (ddq1d[i] - g2[i] * (lv[i] - dq1d[i])) - g1[i] * (lq[i] - q1d[i]);
      }
      const Vec& tau = pinocchio::rnea(model, law_data, lq, lv, la);
      for (int i = 0; i < n; ++i) u[i] = (tau[i] + g3[i] * la[i]) + g4[i] * lv[i];
    }
  }

  void field(const double* x, const double* u, double* dx) {
    for (int i = 0; i < n; ++i) {
      q[i] = x[i];
      v[i] = x[n + i];
      spring[i] = Ks[i] * (x[2 * n + i] - x[i]);      // Ks (q2 - q1)
      tau[i] = spring[i] - D[i] * x[n + i];           // spring - D v1
    }
    pinocchio::aba(model, data, CRef(q), CRef(v), CRef(tau));
    for (int i = 0; i < n; ++i) {
      dx[i] = x[n + i];
      dx[n + i] = data.ddq[i];
      dx[2 * n + i] = x[3 * n + i];
      dx[3 * n + i] = ((u[i] - Dm[i] * x[3 * n + i]) - spring[i]) * invJm[i];
    }
  }

  void rk4(const double* x0, const double* u, double h, std::int64_t m, double* out) {
    const int N = 4 * n;
    std::vector<double> x(x0, x0 + N);
    const double hh = 0.5 * h, h6 = h / 6.0;
    for (std::int64_t s = 0; s < m; ++s) {
      field(x.data(), u, k1.data());
      for (int i = 0; i < N; ++i) xs[i] = x[i] + hh * k1[i];
      field(xs.data(), u, k2.data());
      for (int i = 0; i < N; ++i) xs[i] = x[i] + hh * k2[i];
      field(xs.data(), u, k3.data());
      for (int i = 0; i < N; ++i) xs[i] = x[i] + h * k3[i];
      field(xs.data(), u, k4.data());
      for (int i = 0; i < N; ++i) x[i] = x[i] + h6 * ((k1[i] + 2.0 * (k2[i] + k3[i])) + k4[i]);
    }
    for (int i = 0; i < N; ++i) out[i] = x[i];
  }
};

int first_bad(const double* z, int len, double bound) {
  for (int i = 0; i < len; ++i)
    if (!(std::isfinite(z[i]) && std::fabs(z[i]) < bound)) return i;
  return -1;
}

// The substep count and step size a caller may ask for: 1 <= m <= FJ_MAX_SUBSTEPS (a 64-bit count, so a
// wrapped or negative count is refused, never run as "no step") and a finite step h > 0.
constexpr std::int64_t FJ_MAX_SUBSTEPS = 2147483647;  // 2^31 - 1
constexpr int FJ_REFUSED = -2;
bool valid_steps(double h, std::int64_t m) { return m >= 1 && m <= FJ_MAX_SUBSTEPS && std::isfinite(h) && h > 0.0; }
}  // namespace

extern "C" {

int fj_abi_version() { return 8; }

std::int64_t fj_max_substeps() { return FJ_MAX_SUBSTEPS; }

// A plant of the model described by (ints, reals) (flexarm.native.model_arrays, see _pinocchio_model.hpp)
// and the joint parameters (n each). nullptr when the arrays do not describe an n-joint model.
void* fj_create(const std::int64_t* ints, std::size_t n_ints, const double* reals, std::size_t n_reals, int n,
                const double* Ks, const double* D, const double* Dm, const double* Jm) {
  try {
    Plant* p = new Plant();
    if (!flexarm::build_model(ints, n_ints, reals, n_reals, p->model).empty() || p->model.nq != n ||
        p->model.nv != n) {
      delete p;
      return nullptr;
    }
    p->data = pinocchio::Data(p->model);
    p->n = n;
    p->Ks = Eigen::Map<const Vec>(Ks, n);
    p->D = Eigen::Map<const Vec>(D, n);
    p->Dm = Eigen::Map<const Vec>(Dm, n);
    p->invJm.resize(n);
    for (int i = 0; i < n; ++i) p->invJm[i] = 1.0 / Jm[i];
    for (Vec* w : {&p->q, &p->v, &p->tau, &p->spring}) w->setZero(n);
    for (Vec* w : {&p->k1, &p->k2, &p->k3, &p->k4, &p->xs}) w->setZero(4 * n);
    return p;
  } catch (...) {
    return nullptr;
  }
}

// A twin of the plant h: a copy of its Model (not rebuilt) with fresh Data and work vectors, the
// same joint parameters, nothing bound. nullptr on failure.
void* fj_clone(void* h) {
  try {
    const Plant* s = static_cast<const Plant*>(h);
    Plant* p = new Plant();
    p->model = s->model;
    p->data = pinocchio::Data(p->model);
    p->n = s->n;
    p->Ks = s->Ks; p->D = s->D; p->Dm = s->Dm; p->invJm = s->invJm;
    for (Vec* w : {&p->q, &p->v, &p->tau, &p->spring}) w->setZero(p->n);
    for (Vec* w : {&p->k1, &p->k2, &p->k3, &p->k4, &p->xs}) w->setZero(4 * p->n);
    return p;
  } catch (...) {
    return nullptr;
  }
}

void fj_destroy(void* h) { delete static_cast<Plant*>(h); }

void fj_field(void* h, const double* x, const double* u, double* dx) { static_cast<Plant*>(h)->field(x, u, dx); }

// m RK4 steps of size h from x with u held, written to out; returns -1, or the index of the first
// entry of out that is non-finite or has |value| >= bound; FJ_REFUSED (-2, out untouched) when m or the
// step size is out of range (see valid_steps).
int fj_rk4(void* h, const double* x, const double* u, double step, std::int64_t m, double bound, double* out) {
  Plant* p = static_cast<Plant*>(h);
  if (!valid_steps(step, m)) return FJ_REFUSED;
  p->rk4(x, u, step, m, out);
  return first_bad(out, 4 * p->n, bound);
}

// Bind a run: X (rows, 4n) with X[0] set, U (rows, n) filled by the caller sample by sample (or by the
// bound law, fj_run). Returns 0,
// or FJ_REFUSED (and binds nothing, so fj_advance steps nothing) when m or the step size is out of range
// for a non-empty run. rows = 0 unbinds.
int fj_bind(void* h, double* X, double* U, long rows, double step, std::int64_t m, double bound) {
  Plant* p = static_cast<Plant*>(h);
  if (rows > 0 && !valid_steps(step, m)) {
    p->X = nullptr; p->U = nullptr; p->rows = 0; p->m = 0;
    return FJ_REFUSED;
  }
  p->X = X; p->U = U; p->rows = rows; p->h = step; p->m = m; p->bound = bound;
  return 0;
}

// Sample k of the bound run: -1 when U[k] is finite and X[k + 1] (if k + 1 < rows) was written and is
// finite and below the bound; 4n + i when U[k][i] is non-finite or >= 1e300 in magnitude (nothing
// stepped); i in [0, 4n) for the first bad entry of X[k + 1]; FJ_REFUSED when no run is bound or k is
// outside it.
int fj_advance(void* h, long k) {
  Plant* p = static_cast<Plant*>(h);
  if (p->X == nullptr || k < 0 || k >= p->rows) return FJ_REFUSED;
  const int n = p->n, N = 4 * n;
  const double* u = p->U + k * n;
  const int bad_u = first_bad(u, n, 1e300);
  if (bad_u >= 0) return N + bad_u;
  if (k + 1 >= p->rows) return -1;
  double* next = p->X + (k + 1) * N;
  p->rk4(p->X + k * N, u, p->h, p->m, next);
  return first_bad(next, N, p->bound);
}

// Sample k of several bound runs at once (independent plants, each with its own Model/Data):
// codes[b] = fj_advance(handles[b], k). With threads > 1 the runs are spread over OpenMP threads
// (when compiled with OpenMP); each run's arithmetic is the same as alone.
void fj_advance_batch(void** handles, int count, long k, int* codes, int threads) {
#ifdef _OPENMP
#pragma omp parallel for num_threads(threads) schedule(static) if (threads > 1)
#endif
  for (int b = 0; b < count; ++b) codes[b] = fj_advance(handles[b], k);
}

// Bind a compiled law (kind 1-3, see Plant::control) with its four gain vectors (n each, unused ones may
// be null) and the reference rows (rows of the bound run, n each). kind 0 unbinds. Returns 0, or
// FJ_REFUSED for an unknown kind.
int fj_set_law(void* h, int kind, int qoff, const double* g1, const double* g2, const double* g3,
               const double* g4, const double* Rq, const double* Rdq, const double* Rddq) {
  Plant* p = static_cast<Plant*>(h);
  const int n = p->n;
  if (kind < 0 || kind > 3 || (kind == 3 && qoff != 0 && qoff != 2 * n)) return FJ_REFUSED;
  p->law = kind;
  p->qoff = qoff;
  p->R3 = p->R4 = nullptr;
  p->S[0] = p->S[1] = p->S[2] = nullptr;
  if (kind == 0) { p->Rq = p->Rdq = p->Rddq = nullptr; return 0; }
  for (auto pair : {std::make_pair(&p->g1, g1), std::make_pair(&p->g2, g2), std::make_pair(&p->g3, g3),
                    std::make_pair(&p->g4, g4)})
    *pair.first = pair.second ? Vec(Eigen::Map<const Vec>(pair.second, n)) : Vec(Vec::Zero(n));
  for (Vec* w : {&p->lq, &p->lv, &p->la, &p->lu, &p->lt, &p->la2}) w->setZero(n);
  p->dG.setZero(n, n);
  p->law_data = pinocchio::Data(p->model);
  p->Rq = Rq; p->Rdq = Rdq; p->Rddq = Rddq;
  return 0;
}

// Bind a chapter-6 law (Plant::control), its constants C (row-major), options and the reference rows (q1d, q̇1d,
// q̈1d, q1d⁽³⁾, q1d⁽⁴⁾; rows of the bound run, n each) and the rows of what it logs (rows, n each, written
// sample by sample; owned by the caller):
//  kind 4 (rigid): C = K, Ge, Gv, J_add (n² each), D (n); o0 1: M0, C0, G0 and D q̇ at the measured (q1, q̇1),
//    0: at the reference; logs s (L0);
//  kind 5 (flexible): C = K, Ge, Gv (n² each), Jm, Dm, Ks, D0, kp, ρ̄_J, ρ̄_D, ρ̄_K, φ (n each); o0 feedback
//    0 link / 1 motor, o1 robust 0 none / 1 sign / 2 boundary, o2 gravity 0 reference / 1 estimate; logs
//    q2d, s_m, t_robust (L0, L1, L2).
// Returns 0, or FJ_REFUSED for another kind or a missing log row buffer (nothing bound).
int fj_set_hinf_law(void* h, int kind, int o0, int o1, int o2, const double* C, const double* Rq, const double* Rdq,
                    const double* Rddq, const double* R3, const double* R4, double* L0, double* L1, double* L2) {
  Plant* p = static_cast<Plant*>(h);
  if ((kind != 4 && kind != 5) || L0 == nullptr || (kind == 5 && (L1 == nullptr || L2 == nullptr || R3 == nullptr ||
                                                                 R4 == nullptr)))
    return FJ_REFUSED;
  const int code = fj_set_law(h, 3, 0, nullptr, nullptr, nullptr, nullptr, Rq, Rdq, Rddq);
  if (code != 0) return code;
  const std::size_t n = static_cast<std::size_t>(p->n);
  const std::size_t size = kind == 4 ? 4 * n * n + n : 3 * n * n + 9 * n;
  p->hinf.assign(C, C + size);
  p->opt[0] = o0; p->opt[1] = o1; p->opt[2] = o2;
  p->R3 = R3; p->R4 = R4;
  p->S[0] = L0; p->S[1] = L1; p->S[2] = L2;
  p->law = kind;
  return 0;
}

// Samples k0 <= k < k1 of the bound run with the bound law: U[k] = law(X[k], reference row k), then
// fj_advance(k). Returns -1 when all went through, else the code of the first failing sample (as
// fj_advance) with that sample's index in *k_fail; FJ_REFUSED when no run or no law is bound.
int fj_run(void* h, long k0, long k1, long* k_fail) {
  Plant* p = static_cast<Plant*>(h);
  if (p->X == nullptr || p->law == 0 || k0 < 0 || k1 > p->rows) return FJ_REFUSED;
  const int n = p->n;
  for (long k = k0; k < k1; ++k) {
    p->control(k, p->X + k * 4 * n, p->U + k * n);
    const int code = fj_advance(h, k);
    if (code != -1) { *k_fail = k; return code; }
  }
  return -1;
}

// fj_run over several bound runs (whole rollouts over OpenMP threads, dynamic schedule: a thread on a
// loaded core takes fewer rollouts). Runs with codes[b] != -1 on entry are skipped (already stopped).
void fj_run_batch(void** handles, int count, long k0, long k1, int* codes, long* k_fail, int threads) {
#ifdef _OPENMP
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1) if (threads > 1)
#endif
  for (int b = 0; b < count; ++b)
    if (codes[b] == -1) codes[b] = fj_run(handles[b], k0, k1, k_fail + b);
}

int fj_openmp() {
#ifdef _OPENMP
  return 1;
#else
  return 0;
#endif
}

int fj_first_bad(const double* z, int len, double bound) { return first_bad(z, len, bound); }

// World positions (rows, 3) of frame fid for the configurations Q: row r at Q + r * stride (stride >= n
// doubles: a state buffer's link angles are read in place), out row-major. Indices in long (ABI 8).
void fj_frame_positions(void* h, const double* Q, long rows, long stride, int fid, double* out) {
  Plant* p = static_cast<Plant*>(h);
  const int n = p->n;
  for (long r = 0; r < rows; ++r) {
    const double* q = Q + r * stride;
    for (int i = 0; i < n; ++i) p->q[i] = q[i];
    pinocchio::forwardKinematics(p->model, p->data, p->q);
    const auto& t = pinocchio::updateFramePlacement(p->model, p->data, fid).translation();
    for (int k = 0; k < 3; ++k) out[3 * r + k] = t[k];
  }
}

// fj_frame_positions for several plants over OpenMP threads (dynamic schedule, as fj_run_batch): plant b
// from Qs[b] (rows[b] rows, strides[b] apart) into outs[b], frame fids[b].
void fj_frame_positions_batch(void** handles, int count, const double** Qs, const long* rows, const long* strides,
                              const int* fids, double** outs, int threads) {
#ifdef _OPENMP
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1) if (threads > 1)
#endif
  for (int b = 0; b < count; ++b) fj_frame_positions(handles[b], Qs[b], rows[b], strides[b], fids[b], outs[b]);
}
}
