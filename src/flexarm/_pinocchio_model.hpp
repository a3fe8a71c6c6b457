// A Pinocchio model rebuilt from flat arrays (flexarm.native.model_arrays), shared by the compiled kernels.
//
// Why not model.loadFromString(model.saveToString()): boost serialization's headers and templates cost
// each kernel ~30 s of compile time (the plant step: 58 s with them, 27 s without). The arrays carry
// every field the kernels' algorithms read (tree, joint types and axes, joint placements, body inertias,
// armature, gravity, frames), copied value by value, so rnea/aba/crba/regressor/kinematics give bitwise
// the results of the Python model:
//  - a joint is rebuilt as the same class (JointModelRZ and JointModelRevoluteUnaligned(0, 0, 1) round
//    differently), an unaligned axis copied as is (the Vector3 constructor does not renormalise);
//  - a body inertia is assigned, not appended (appendBodyToJoint re-forms the lever as
//    (0 + m c) / (0 + m), which may round);
//  - frames are pushed as they are (addFrame would merge same-named frames and shift the indices).
// Names and limits are not carried: no kernel algorithm reads them.
//
// joint_torque_regressor: Pinocchio's computeJointTorqueRegressor without compiling it (see there).
//
// Layout (version FLEXARM_MODEL_LAYOUT; the Python side writes the same numbers):
//   ints  = [layout, njoints, nframes, nv, (parent, kind) for joints 1.., (parentJoint, parentFrame, type)
//            for frames 1..]
//   reals = [gravity linear (3) angular (3), armature (nv), per joint 1..: axis (3), rotation (9, row-major),
//            translation (3), mass, lever (3), inertia (6: xx, yx, yy, zx, zy, zz), per frame 1..:
//            rotation (9, row-major), translation (3)]
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include <pinocchio/multibody.hpp>

namespace flexarm {

constexpr std::int64_t FLEXARM_MODEL_LAYOUT = 1;
// joint kinds (flexarm.native.JOINT_KINDS)
enum JointKind : std::int64_t { RX = 1, RY, RZ, PX, PY, PZ, REVOLUTE_UNALIGNED, PRISMATIC_UNALIGNED };
constexpr std::size_t REALS_PER_JOINT = 25, REALS_PER_FRAME = 12;

inline pinocchio::SE3 placement_from(const double* r) {
  pinocchio::SE3::Matrix3 R;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R(i, j) = r[3 * i + j];
  return pinocchio::SE3(R, pinocchio::SE3::Vector3(r[9], r[10], r[11]));
}

inline pinocchio::JointModel joint_from(std::int64_t kind, const double* axis) {
  const Eigen::Vector3d a(axis[0], axis[1], axis[2]);
  switch (kind) {
    case RX: return pinocchio::JointModelRX();
    case RY: return pinocchio::JointModelRY();
    case RZ: return pinocchio::JointModelRZ();
    case PX: return pinocchio::JointModelPX();
    case PY: return pinocchio::JointModelPY();
    case PZ: return pinocchio::JointModelPZ();
    case REVOLUTE_UNALIGNED: return pinocchio::JointModelRevoluteUnaligned(a);
    case PRISMATIC_UNALIGNED: return pinocchio::JointModelPrismaticUnaligned(a);
    default: throw std::invalid_argument("unknown joint kind " + std::to_string(kind));
  }
}

// model := the model the arrays describe. Returns "" or what is wrong with the arrays (their sizes, a
// parent index, a joint kind): the Python side checks the model first, so a message here means the two
// sides disagree on the layout.
inline std::string build_model(const std::int64_t* ints, std::size_t n_ints, const double* reals,
                               std::size_t n_reals, pinocchio::Model& model) {
  if (n_ints < 4 || ints[0] != FLEXARM_MODEL_LAYOUT) return "model arrays: unknown layout";
  const std::int64_t njoints = ints[1], nframes = ints[2], nv = ints[3];
  if (njoints < 1 || nframes < 1 || nv < 0) return "model arrays: bad counts";
  const std::size_t nj = static_cast<std::size_t>(njoints - 1), nf = static_cast<std::size_t>(nframes - 1);
  if (n_ints != 4 + 2 * nj + 3 * nf) return "model arrays: wrong number of ints";
  if (n_reals != 6 + static_cast<std::size_t>(nv) + REALS_PER_JOINT * nj + REALS_PER_FRAME * nf)
    return "model arrays: wrong number of reals";
  model = pinocchio::Model();
  const std::int64_t* ji = ints + 4;
  const double* jr = reals + 6 + nv;
  for (std::size_t j = 0; j < nj; ++j, ji += 2, jr += REALS_PER_JOINT) {
    if (ji[0] < 0 || ji[0] > static_cast<std::int64_t>(j)) return "model arrays: bad parent of joint " + std::to_string(j + 1);
    if (ji[1] < RX || ji[1] > PRISMATIC_UNALIGNED) return "model arrays: unknown kind of joint " + std::to_string(j + 1);
    const auto id = model.addJoint(static_cast<pinocchio::JointIndex>(ji[0]), joint_from(ji[1], jr), placement_from(jr + 3),
                                   "joint_" + std::to_string(j + 1));
    const double* in = jr + 15;
    Eigen::Matrix<double, 6, 1> I6;
    for (int k = 0; k < 6; ++k) I6[k] = in[4 + k];
    model.inertias[id] = pinocchio::Inertia(in[0], pinocchio::Inertia::Vector3(in[1], in[2], in[3]),
                                            pinocchio::Symmetric3(I6));
  }
  if (model.nv != nv) return "model arrays: nv disagrees with the joints";
  for (std::int64_t k = 0; k < nv; ++k) model.armature[k] = reals[6 + k];
  model.gravity = pinocchio::Motion(pinocchio::Motion::Vector3(reals[0], reals[1], reals[2]),
                                    pinocchio::Motion::Vector3(reals[3], reals[4], reals[5]));
  const std::int64_t* fi = ji;
  const double* fr = jr;
  for (std::size_t f = 0; f < nf; ++f, fi += 3, fr += REALS_PER_FRAME) {
    if (fi[0] < 0 || fi[0] >= njoints || fi[1] < 0 || fi[1] >= nframes)  // a reduced model's frame may be its own parent
      return "model arrays: bad parent of frame " + std::to_string(f + 1);
    model.frames.push_back(pinocchio::Frame("frame_" + std::to_string(f + 1), static_cast<pinocchio::JointIndex>(fi[0]),
                                            static_cast<pinocchio::FrameIndex>(fi[1]), placement_from(fr),
                                            static_cast<pinocchio::FrameType>(fi[2])));
    model.nframes += 1;
  }
  return "";
}

// Pinocchio's joint torque regressor for VectorXd arguments, the instantiation libpinocchio_default ships
// and the Python bindings call. regressor.hpp declares computeJointTorqueRegressor `inline`, and an
// explicit instantiation declaration (extern template) does not stop a compiler from instantiating an
// inline function: including regressor.hpp and calling it costs a kernel ~35 s of front end plus its
// optimisation. So the template is declared here, with the same signature and the library's extern
// instantiation, without its definition: the call links to the library's copy (the same code the Python
// path runs, so the same bits). Do not include <pinocchio/algorithm/regressor.hpp> next to this: its
// definition would be instantiated again (correct, only slow).
}  // namespace flexarm

namespace pinocchio {
template <typename Scalar, int Options, template <typename, int> class JointCollectionTpl, typename ConfigVectorType,
          typename TangentVectorType1, typename TangentVectorType2>
inline typename DataTpl<Scalar, Options, JointCollectionTpl>::MatrixXs& computeJointTorqueRegressor(
    const ModelTpl<Scalar, Options, JointCollectionTpl>& model, DataTpl<Scalar, Options, JointCollectionTpl>& data,
    const Eigen::MatrixBase<ConfigVectorType>& q, const Eigen::MatrixBase<TangentVectorType1>& v,
    const Eigen::MatrixBase<TangentVectorType2>& a);

extern template PINOCCHIO_EXPLICIT_INSTANTIATION_DECLARATION_DLLAPI context::MatrixXs&
computeJointTorqueRegressor<context::Scalar, context::Options, JointCollectionDefaultTpl, context::VectorXs,
                            context::VectorXs, context::VectorXs>(const Model&, Data&,
                                                                  const Eigen::MatrixBase<context::VectorXs>&,
                                                                  const Eigen::MatrixBase<context::VectorXs>&,
                                                                  const Eigen::MatrixBase<context::VectorXs>&);
}  // namespace pinocchio

namespace flexarm {
// Y(q, v, a) (n, 10 (njoints - 1)) into data.jointTorqueRegressor, by libpinocchio_default's instantiation.
inline const Eigen::MatrixXd& joint_torque_regressor(const pinocchio::Model& model, pinocchio::Data& data,
                                                     const Eigen::VectorXd& q, const Eigen::VectorXd& v,
                                                     const Eigen::VectorXd& a) {
  return pinocchio::computeJointTorqueRegressor(model, data, q, v, a);
}
}  // namespace flexarm
