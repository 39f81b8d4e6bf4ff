// Eigen for the fitting library's numerics, and its matrix aliases. GCC 12 reports
// -W(maybe-)uninitialized inside its own AVX-512 intrinsics when Eigen's packet code is inlined
// with -march=native: a false positive (GCC PR 105593), silenced for Eigen only, as in
// core/models/controller.cpp. Include this first: the intrinsics headers must be first seen
// inside the push/pop.
#pragma once
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <Eigen/Dense>
#pragma GCC diagnostic pop

namespace cvsid::fitting::eigen {
using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
}  // namespace cvsid::fitting::eigen
