// Pinocchio's ABA, RNEA and joint torque regressor split at the configuration q, shared by the compiled kernels
// (observers/_sliding.cpp, control/_laws.cpp).
//
// Each step below is the same statements as Pinocchio's own (pinocchio/src/algorithm/aba.hxx, rnea.hxx,
// regressor.hxx) on the same operands, split into what depends on q only (the joint placements liMi, the
// articulated inertias) and what depends on the velocity, the acceleration or the torque, so that a kernel
// evaluating several of them at one q computes the q part once. Every result is bitwise Pinocchio's (the
// kernels' tests compare with the Python path, which calls Pinocchio's functions). Only for the joint types of
// Split (1-DOF revolute and prismatic, aligned or not); a kernel whose model has another joint calls Pinocchio's
// full functions instead.
#pragma once

#include <vector>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/spatial.hpp>

namespace flexarm::split {
using Vec = Eigen::VectorXd;

// ------------------------------------------------------------------ ABA and RNEA
// The observer evaluates its right-hand side 4m times per sample at only 2m + 1 link positions (RK4's
// stages 2 and 3 share their instant, as do stage 4 and the next step's stage 1), and θd's jet evaluates
// RNEA twice and ABA once at the same position. pinocchio::aba / rnea redo the joint transforms and (ABA)
// the articulated-body inertias at every call. Below, the same statements as Pinocchio's local-convention
// ABA and its RNEA (pinocchio/src/algorithm/aba.hxx, rnea.hxx), split into what depends on q only (the joint
// placements liMi, and on demand the articulated inertias with U, D⁻¹ of calc_aba) and what depends on the
// velocity and the torque, and without the extras ABA computes that the ddq does not use (the link
// accelerations a, the forces f of pass 3, the final force pass). Each value is computed by the same
// expression on the same operands as in Pinocchio, so every result is bitwise that of pinocchio::aba /
// rnea (tests/test_native_observer.py: the compiled observer and laws equal the Python path, which calls
// Pinocchio's own functions). Only joints whose velocity-only update calc(data, Blank, v) is the velocity
// part of calc(data, q, v) use it (1-DOF revolute and prismatic, aligned or not); any other joint makes the
// kernels call pinocchio::aba / rnea.
using pinocchio::JointIndex;
using Model = pinocchio::Model;
using Data = pinocchio::Data;

// The split steps are run for the joint types whose calc(data, Blank, v) is exactly the velocity part of
// calc(data, q, v) (1-DOF revolute and prismatic, aligned or not) and instantiated for these eight only, not
// through Pinocchio's visitor for every type of its collection (that halved the compiler time of this file).
template <typename... JointModels>
struct SplitJoints {
  // whether the joint is of one of the types
  static bool covers(const pinocchio::JointModel& jmodel) {
    return ((boost::get<JointModels>(&jmodel.toVariant()) != nullptr) || ...);
  }
  // Step::algo(jmodel, jdata, args...) with the joint's own types
  template <typename Step, typename... Args>
  static void run(const pinocchio::JointModel& jmodel, pinocchio::JointData& jdata, Args&&... args) {
    if (!(visit<Step, JointModels>(jmodel, jdata, args...) || ...))
      throw std::logic_error("flexarm: the split ABA/RNEA reached a joint type it does not cover");
  }

 private:
  template <typename Step, typename JM, typename... Args>
  static bool visit(const pinocchio::JointModel& jmodel, pinocchio::JointData& jdata, Args&... args) {
    const JM* jm = boost::get<JM>(&jmodel.toVariant());
    if (jm == nullptr) return false;
    Step::algo(*jm, boost::get<typename JM::JointDataDerived>(jdata.toVariant()), args...);
    return true;
  }
};
// the split steps inlined into their loops (Pinocchio's small spatial-algebra functions were calls: -O3 left
// Inertia * Motion, SE3::actInv and the 6x6 SE3actOn out of line); inlining does not change a rounding
#define FLEXARM_FLATTEN __attribute__((flatten))
using Split = SplitJoints<pinocchio::JointModelRX, pinocchio::JointModelRY, pinocchio::JointModelRZ,
                          pinocchio::JointModelRevoluteUnaligned, pinocchio::JointModelPX, pinocchio::JointModelPY,
                          pinocchio::JointModelPZ, pinocchio::JointModelPrismaticUnaligned>;

// the velocity-only joint update calc(data, Blank, v)
template <typename JointModel>
void velocity_calc(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, const Vec& v) {
  jmodel.derived().calc(jdata.derived(), pinocchio::Blank(), v);
}

// q part of a forward pass: the joint transform and liMi (ABA's and RNEA's first statements)
struct ConfigStep {
  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, const Model& model,
                   Data& data, const Vec& q) {
    const JointIndex i = jmodel.id();
    jmodel.calc(jdata.derived(), q);
    data.liMi[i] = model.jointPlacements[i] * jdata.M();
  }
};

// q part of ABA's backward pass: calc_aba (U, D⁻¹, UD⁻¹, Ia - UD⁻¹Uᵀ) and the parent's articulated inertia
struct ArticulateStep {
  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, const Model& model,
                   Data& data) {
    const JointIndex i = jmodel.id();
    const JointIndex parent = model.parents[i];
    typename pinocchio::Inertia::Matrix6& Ia = data.Yaba[i];
    jmodel.calc_aba(jdata.derived(), jmodel.jointVelocitySelector(model.armature), Ia, parent > 0);
    if (parent > 0) data.Yaba[parent] += pinocchio::impl::internal::SE3actOn<double>::run(data.liMi[i], Ia);
  }
};

// The motion statements of RneaForwardStep and JointTorqueRegressorForwardStep (the same in both) at the stored
// q: the velocity-only joint update, the body velocity v_i and acceleration a_gf,i (for these joints RNEA's
// JointMappedVelocitySelector(a) and the regressor's jointVelocitySelector(a) are the same entry)
template <typename JointModel>
void motion_step(const pinocchio::JointModelBase<JointModel>& jmodel,
                 pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, const Model& model,
                 Data& data, const Vec& v, const Vec& a) {
  const JointIndex i = jmodel.id();
  const JointIndex parent = model.parents[i];
  velocity_calc(jmodel, jdata, v);
  data.v[i] = jdata.v();
  if (parent > 0) data.v[i] += data.liMi[i].actInv(data.v[parent]);
  data.a_gf[i] = jdata.c() + (data.v[i] ^ jdata.v());
  data.a_gf[i] += jdata.S() * jmodel.JointMappedVelocitySelector(a);
  data.a_gf[i] += data.liMi[i].actInv(data.a_gf[parent]);
}

// RneaForwardStep at the stored q
struct RneaVelocityStep {
  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, const Model& model,
                   Data& data, const Vec& v, const Vec& a) {
    const JointIndex i = jmodel.id();
    motion_step(jmodel, jdata, model, data, v, a);
    model.inertias[i].__mult__(data.v[i], data.h[i]);
    model.inertias[i].__mult__(data.a_gf[i], data.f[i]);
    data.f[i] += data.v[i].cross(data.h[i]);
  }
};

// AbaLocalConventionForwardStep1 at the stored q (its Yaba[i] = I_i is in the articulated part)
struct AbaVelocityStep1 {
  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, const Model& model,
                   Data& data, const Vec& v) {
    const JointIndex i = jmodel.id();
    const JointIndex parent = model.parents[i];
    velocity_calc(jmodel, jdata, v);
    data.v[i] = jdata.v();
    if (parent > 0) data.v[i] += data.liMi[i].actInv(data.v[parent]);
    data.a_gf[i] = jdata.c() + (data.v[i] ^ jdata.v());
    data.h[i] = model.inertias[i] * data.v[i];
    data.f[i] = data.v[i].cross(data.h[i]);
  }
};

// AbaLocalConventionBackwardStep with the articulated inertias and U, D⁻¹ of the stored q
struct AbaVelocityStep2 {
  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, const Model& model,
                   Data& data) {
    const JointIndex i = jmodel.id();
    const JointIndex parent = model.parents[i];
    const typename pinocchio::Inertia::Matrix6& Ia = data.Yaba[i];
    jmodel.jointVelocitySelector(data.u) -= jdata.S().transpose() * data.f[i];
    if (parent > 0) {
      pinocchio::Force& pa = data.f[i];
      pa.toVector().noalias() += Ia * data.a_gf[i].toVector() + jdata.UDinv() * jmodel.jointVelocitySelector(data.u);
      data.f[parent] += data.liMi[i].act(pa);
    }
  }
};

// AbaLocalConventionForwardStep2 down to ddq (the a and f it sets after are not used here)
struct AbaVelocityStep3 {
  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, const Model& model,
                   Data& data) {
    const JointIndex i = jmodel.id();
    const JointIndex parent = model.parents[i];
    data.a_gf[i] += data.liMi[i].actInv(data.a_gf[parent]);
    jmodel.jointVelocitySelector(data.ddq).noalias() =
        jdata.Dinv() * jmodel.jointVelocitySelector(data.u) - jdata.UDinv().transpose() * data.a_gf[i].toVector();
    data.a_gf[i] += jdata.S() * jmodel.jointVelocitySelector(data.ddq);
  }
};


// ------------------------------------------------------------------ the joint torque regressor
// JointTorqueRegressorForwardStep at the stored q
struct RegressorVelocityStep {
  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, const Model& model,
                   Data& data, const Vec& v, const Vec& a) {
    motion_step(jmodel, jdata, model, data, v, a);
  }
};

// pinocchio::bodyRegressor(v, a, res) (regressor.hxx, with its details::crossBigL and addBigL): the same statements,
// here because including <pinocchio/algorithm/regressor.hpp> would double a kernel's compile time
inline void body_regressor(const pinocchio::Motion& v, const pinocchio::Motion& a, Data::BodyRegressorType& res) {
  using Scalar = double;
  using Symmetric3 = pinocchio::Symmetric3;
  using SkewSquare = Symmetric3::SkewSquare;
  res.template block<3, 1>(pinocchio::Motion::LINEAR, 0) = a.linear() + v.angular().cross(v.linear());
  const Eigen::Block<Data::BodyRegressorType, 3, 1>& acc = res.template block<3, 1>(pinocchio::Motion::LINEAR, 0);
  res.template block<3, 3>(pinocchio::Motion::LINEAR, 1) = Symmetric3(SkewSquare(v.angular())).matrix();
  pinocchio::addSkew(a.angular(), res.template block<3, 3>(pinocchio::Motion::LINEAR, 1));
  res.template block<3, 6>(pinocchio::Motion::LINEAR, 4).setZero();
  res.template block<3, 1>(pinocchio::Motion::ANGULAR, 0).setZero();
  pinocchio::skew(-acc, res.template block<3, 3>(pinocchio::Motion::ANGULAR, 1));
  Eigen::Block<Data::BodyRegressorType, 3, 6> L = res.template block<3, 6>(pinocchio::Motion::ANGULAR, 4);
  {  // details::crossBigL(v.angular(), L)
    const auto& w = v.angular();
    L << Scalar(0), -w[2] * w[0], -w[2] * w[1], w[1] * w[0], w[1] * w[1] - w[2] * w[2], w[2] * w[1], w[2] * w[0],
        w[2] * w[1], Scalar(0), w[2] * w[2] - w[0] * w[0], -w[1] * w[0], -w[2] * w[0], -w[1] * w[0],
        w[0] * w[0] - w[1] * w[1], w[1] * w[0], -w[2] * w[1], w[2] * w[0], Scalar(0);
  }
  {  // details::addBigL(a.angular(), L)
    const auto& w = a.angular();
    L(0, 0) += w[0];
    L(0, 1) += w[1];
    L(0, 3) += w[2];
    L(1, 1) += w[0];
    L(1, 2) += w[1];
    L(1, 4) += w[2];
    L(2, 3) += w[0];
    L(2, 4) += w[1];
    L(2, 5) += w[2];
  }
}

// JointTorqueRegressorBackwardStep's row of joint j for body i's regressor B: S_jᵀ B (into the rows idx_v of Yb)
struct RegressorRowStep {
  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata, Eigen::MatrixXd& Yb,
                   const Data::BodyRegressorType& B) {
    Yb.block(jmodel.idx_v(), 0, jmodel.nv(), 10) = jdata.S().transpose() * B;
  }
};

// Y(q, v, a) - Y0(q, w, 0) on the columns `cols` of Pinocchio's joint torque regressor (n, 10 nbodies), Y0 with
// gravity off: the Slotine-Li form Y(q, q̇, q̇r, q̈r) = Y(q, (q̇ + q̇r)/2, q̈r) - Y0(q, (q̇ - q̇r)/2, 0) that the
// laws form from two pinocchio::computeJointTorqueRegressor calls. Here: the joint placements once for both,
// and the backward pass transforms only the requested columns of each body's regressor (Pinocchio transforms a
// 6x10 set column by column, forceSet::se3Action, so the others do not enter them) and writes no zero matrix.
// Entry (i, k) is bitwise Ya(i, cols[k]) - Ym(i, cols[k]) of the two full calls.
struct SlotineLi {
  std::vector<std::vector<int>> local, slot;  // per joint 1..: its body's requested columns (0..9) and their k
  Data data;
  pinocchio::Motion no_gravity = pinocchio::Motion::Zero();
  std::vector<pinocchio::Motion> va, aa;  // the first pass's velocities and accelerations
  Eigen::MatrixXd Ya, Ym;                 // a body's rows (n, 10)
  Data::BodyRegressorType Ba, Bm;
  int r = 0;

  void setup(const Model& model, const std::vector<long>& cols) {
    data = Data(model);
    const std::size_t nj = static_cast<std::size_t>(model.njoints);
    local.assign(nj, {});
    slot.assign(nj, {});
    for (std::size_t k = 0; k < cols.size(); ++k) {
      const long c = cols[k];
      local[1 + c / 10].push_back(static_cast<int>(c % 10));
      slot[1 + c / 10].push_back(static_cast<int>(k));
    }
    va.assign(nj, pinocchio::Motion::Zero());
    aa.assign(nj, pinocchio::Motion::Zero());
    Ya.setZero(model.nv, 10);
    Ym.setZero(model.nv, 10);
    r = static_cast<int>(cols.size());
  }

  // the forward pass of computeJointTorqueRegressor at the configured q (v, a, the gravity g)
  void forward(const Model& model, const Vec& v, const Vec& a, const pinocchio::Motion& g) {
    data.v[0].setZero();
    data.a_gf[0] = -g;
    for (JointIndex j = 1; j < (JointIndex)model.njoints; ++j)
      Split::run<RegressorVelocityStep>(model.joints[j], data.joints[j], model, data, v, a);
  }

  // out[i * ld + k] = (Y(q, v, a) - Y0(q, w, 0))(i, cols[k]) for the n rows i
  FLEXARM_FLATTEN void compute(const Model& model, const Vec& q, const Vec& v, const Vec& a, const Vec& w,
                               const Vec& zero, double* out, int ld) {
    for (JointIndex j = 1; j < (JointIndex)model.njoints; ++j)
      Split::run<ConfigStep>(model.joints[j], data.joints[j], model, data, q);
    forward(model, v, a, model.gravity);
    for (JointIndex j = 1; j < (JointIndex)model.njoints; ++j) { va[j] = data.v[j]; aa[j] = data.a_gf[j]; }
    forward(model, w, zero, no_gravity);
    const int n = model.nv;
    for (int i = 0; i < n; ++i)
      for (int k = 0; k < r; ++k) out[i * ld + k] = 0.0;  // rows outside a body's support: Pinocchio's 0 - 0
    for (JointIndex i = (JointIndex)model.njoints - 1; i > 0; --i) {
      const std::vector<int>& cs = local[i];
      if (cs.empty()) continue;
      body_regressor(va[i], aa[i], Ba);
      body_regressor(data.v[i], data.a_gf[i], Bm);
      for (JointIndex j = i; j > 0; j = model.parents[j]) {
        Split::run<RegressorRowStep>(model.joints[j], data.joints[j], Ya, Ba);
        Split::run<RegressorRowStep>(model.joints[j], data.joints[j], Ym, Bm);
        const int row = model.joints[j].idx_v();
        for (std::size_t c = 0; c < cs.size(); ++c)
          out[row * ld + slot[i][c]] = Ya(row, cs[c]) - Ym(row, cs[c]);
        if (model.parents[j] > 0)
          for (const int c : cs) {
            Data::BodyRegressorType::ColXpr fa = Ba.col(c), fm = Bm.col(c);
            pinocchio::forceSet::se3Action<pinocchio::SETTO>(data.liMi[j], Ba.col(c), fa);
            pinocchio::forceSet::se3Action<pinocchio::SETTO>(data.liMi[j], Bm.col(c), fm);
          }
      }
    }
  }
};

}  // namespace flexarm::split
